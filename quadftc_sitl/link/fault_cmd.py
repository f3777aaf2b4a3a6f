"""``quadftc fault``: inject or clear a motor fault on a running vehicle, by hand.

Sends MAV_CMD_INJECT_FAILURE (COMMAND_LONG) exactly as ``quadftc run`` does for a scenario's
fault schedule, and prints the COMMAND_ACK and the vehicle's STATUSTEXT. Default connection:
``udpout:127.0.0.1:14580``, the vehicle's command port (``quadftc vehicle --cmd``).
"""
from __future__ import annotations

import sys

from pymavlink.dialects.v20 import common as mavlink

from .driver import DriverError, GroundScript, RESULT_NAMES, fault_command_params
from .options import OptionError, add_key_arg, key_from_args


def register(sub) -> None:
    p = sub.add_parser("fault", help="inject or clear a motor fault on a running vehicle",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--motor", type=int, default=0, help="motor 1..4 (0 = all; default 0)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--loss", type=float, help="loss of effectiveness in [0, 1] (1 = motor off)")
    g.add_argument("--clear", action="store_true", help="clear the fault (loss 0)")
    g.add_argument("--off", action="store_true", help="motor off (loss 1)")
    p.add_argument("--connect", default="udpout:127.0.0.1:14580",
                   help="connection to the vehicle (default udpout:127.0.0.1:14580, its --cmd "
                        "port; udpin:127.0.0.1:14550 to use its GCS stream instead)")
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for the vehicle")
    add_key_arg(p)   # sign the command (a vehicle with a key refuses unsigned ones)
    p.set_defaults(func=main)


def main(args) -> int:
    loss = 0.0 if args.clear else 1.0 if args.off else args.loss
    params = fault_command_params(args.motor, loss)
    try:
        key = key_from_args(args)
    except OptionError as e:
        print(f"quadftc fault: {e}", file=sys.stderr)
        return 2
    d = GroundScript(args.connect)
    if key is not None:
        from . import signing
        signing.enable(d.ep.mav, key, d.ep.link)
    try:
        d.wait_heartbeat(args.timeout) if args.connect.startswith("udpin") else None
        res, texts = d.command(mavlink.MAV_CMD_INJECT_FAILURE, params,
                               timeout=max(0.2, args.timeout / 5))
    except DriverError as e:
        print(f"quadftc fault: {e}", file=sys.stderr)
        return 1
    finally:
        d.close()
    print(f"COMMAND_ACK INJECT_FAILURE (420) {' '.join(f'{x:g}' for x in params[:4])}: "
          f"{RESULT_NAMES.get(res, res)}")
    for t in texts:
        print(f"STATUSTEXT: {t}")
    return 0 if res == mavlink.MAV_RESULT_ACCEPTED else 1
