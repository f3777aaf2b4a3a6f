"""What the vehicle and the controller process share: stopping cleanly, surviving their input."""
from __future__ import annotations

import os
import signal
import sys
import traceback


class NodeBase:
    """SIGINT/SIGTERM set ``stop`` (the loop then closes its links and the recording cleanly);
    an exception in a message handler is counted in ``handler_errors`` and the first five are
    printed, but never stop the process: no input may crash it."""

    stop = False
    handler_errors = 0

    def install_signals(self) -> None:
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, signum, frame) -> None:
        self.stop = True

    def _handler_error(self, e: Exception) -> None:
        self.handler_errors += 1
        if self.handler_errors <= 5:
            traceback.print_exception(e, file=sys.stderr)


def run_loop(node, process: str) -> int:
    """``node.run()``, the flight loop. With ``QUADFTC_PROFILE=DIR`` in the environment, the
    loop alone (not the imports or the start) runs under cProfile and its statistics go to
    ``DIR/<process>-<pid>.pstats``: where a lockstep step's time goes in each process (the
    waits, the socket calls, the codec, the shell); ``tools/bench.py --only profile`` reads
    them. Off (the default), this is ``node.run()`` and nothing else."""
    out = os.environ.get("QUADFTC_PROFILE")
    if not out:
        return node.run()
    import cProfile
    prof = cProfile.Profile()
    try:
        return prof.runcall(node.run)
    finally:
        try:
            prof.dump_stats(os.path.join(out, f"{process}-{os.getpid()}.pstats"))
        except OSError as e:
            print(f"QUADFTC_PROFILE: {e}", file=sys.stderr)


def exit_now(code: int, launched: bool) -> int:
    """A node launched by ``quadftc run`` (``launched``: it has a record stream) whose links and
    recording are closed ends here, without the interpreter's teardown of numba and the rest
    (a second or more that the run would wait for); otherwise returns ``code``."""
    if not launched:
        return code
    for f in (sys.stdout, sys.stderr):
        try:
            f.flush()
        except Exception:
            pass
    os._exit(code)
