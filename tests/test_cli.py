"""The ``quadftc`` command line: one convention (docs/cli.md), help everywhere, one-line errors.

Parsing runs in this process (cli.main with argv); what depends on a fresh interpreter (what
``--help`` imports, a dependency that fails to import, ``--version``) runs ``python -m
quadftc_sitl.cli`` in a subprocess.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from quadftc_sitl import cli

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "quadftc_sitl.cli"]
PATHS = [path for path, _ in cli.command_parsers()]


def _main(capsys, *argv) -> tuple[int, str, str]:
    try:
        code = cli.main([str(a) for a in argv])
    except SystemExit as e:   # argparse's --help and usage errors
        code = e.code
    out = capsys.readouterr()
    return code, out.out, out.err


def test_every_command_and_sub_action_is_found():
    names = {" ".join(p) for p in PATHS}
    assert set(cli.COMMANDS) <= names
    assert {"log check", "log recover", "campaign run", "campaign report", "campaign export",
            "campaign scenario", "campaign verify"} <= names


@pytest.mark.parametrize("path", PATHS, ids=[" ".join(p) for p in PATHS])
@pytest.mark.parametrize("flag", ["--help", "-h"])
def test_help_of_every_command_exits_0(capsys, path, flag):
    code, out, err = _main(capsys, *path, flag)
    assert code == 0, err
    assert out.startswith("usage: quadftc " + " ".join(path)), out[:200]


def test_top_level_help_and_version_in_a_fresh_interpreter():
    """--help lists every command and imports no numba, no flight core; --version prints the
    package version and, in this checkout, the commit."""
    probe = ("import sys, runpy\nsys.argv = ['quadftc', '--help']\n"
             "try:\n    runpy.run_module('quadftc_sitl.cli', run_name='__main__')\n"
             "except SystemExit as e:\n    assert e.code == 0, e.code\n"
             "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'numba'\n"
             "             or m.startswith(('quadftc_sitl.core', 'quadftc_sitl.controllers')))\n"
             "print('IMPORTED', bad)\n")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "IMPORTED []" in r.stdout, r.stdout[-300:]
    for name in cli.COMMANDS:
        assert re.search(rf"^\s+{name}\b", r.stdout, re.M), name
    v = subprocess.run(CLI + ["--version"], capture_output=True, text=True, timeout=60)
    assert v.returncode == 0, v.stderr
    from importlib.metadata import version
    assert v.stdout.startswith(f"quadftc-sitl {version('quadftc-sitl')}"), v.stdout
    if (ROOT / ".git").exists():
        assert re.match(r"quadftc-sitl \S+\+g[0-9a-f]{12}", v.stdout), v.stdout


def test_run_driver_imports_no_numba_with_a_warm_cache(tmp_path):
    """``quadftc run --law NAME`` with the compiled cache warm: the driver (this probe's
    process) imports no numba and no flight core; only its two children do. (A cache the
    driver took for cold, which it was for every run until numba's index files were looked
    for a directory down, cost each run a load of the whole core first.)"""
    from quadftc_sitl.core.jitcache import cache_is_warm
    from quadftc_sitl.sim import ensure_compiled
    ensure_compiled()
    assert cache_is_warm()
    probe = ("import sys, runpy\n"
             f"sys.argv = ['quadftc', 'run', 'scenario2', '--law', 'nn_anftsmc', '--steps', "
             f"'200', '--no-report', '--gcs', 'none', '--quiet', '--out', {str(tmp_path)!r}]\n"
             "try:\n    runpy.run_module('quadftc_sitl.cli', run_name='__main__')\n"
             "except SystemExit as e:\n    assert e.code in (0, None), e.code\n"
             "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'numba'\n"
             "             or m.startswith(('quadftc_sitl.sim', 'quadftc_sitl.controllers')))\n"
             "print('IMPORTED', bad)\n")
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                       timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "IMPORTED []" in r.stdout, r.stdout[-300:]
    assert (tmp_path / "scenario2" / "nn_anftsmc.mcap").is_file()


def test_a_dependency_that_fails_to_import_is_named(tmp_path):
    """numba that does not import: the error names numba (exit 1), not 'invalid choice'."""
    fake = tmp_path / "numba"
    fake.mkdir()
    (fake / "__init__.py").write_text("raise ImportError('numba is broken here (test)')\n")
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{ROOT}")
    # (``run --help`` needs no numba at all: the run driver imports none before its children
    # start, so it is not among these)
    for argv in (["compare", "scenario1"], ["lemma1"]):
        r = subprocess.run(CLI + argv, capture_output=True, text=True, timeout=60, env=env,
                           cwd=tmp_path)
        assert r.returncode == 1, (argv, r.returncode, r.stderr)
        assert "numba is broken here (test)" in r.stderr, r.stderr
        assert f"{os.sep}numba{os.sep}__init__.py" in r.stderr   # where: numba itself
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "invalid choice" not in r.stderr and "Traceback" not in r.stderr, r.stderr
    # numba not installed at all: named as the module that is missing
    (fake / "__init__.py").write_text("raise ModuleNotFoundError(\"No module named 'numba'\", "
                                      "name='numba')\n")
    r = subprocess.run(CLI + ["lemma1"], capture_output=True, text=True, timeout=60, env=env,
                       cwd=tmp_path)
    assert r.returncode == 1 and "cannot import numba" in r.stderr, r.stderr
    r = subprocess.run(CLI + ["--help"], capture_output=True, text=True, timeout=60, env=env)
    assert r.returncode == 0 and "campaign" in r.stdout   # the help needs no numba


BAD = [
    (["lemma1", "--preset", "X"], "unknown preset 'X'"),
    (["lemma1", "--seconds", "-1"], "--seconds"),
    (["run", "--preset", "X"], "unknown preset 'X'"),
    (["run", "--law", "nope"], "unknown law 'nope'"),
    (["run", "--law", ""], "no law given"),
    (["run", "--timeout-ms", "abc"], "milliseconds"),
    (["run", "--ctl-timeout-s", "-2"], "--ctl-timeout-s"),
    (["run", "nominal", "--scenario", "scenario1"], "two scenarios"),
    (["compare", "--law", "smc@X"], "unknown preset 'X'"),
    (["compare", "--laws", "smc", "bogus"], "unknown law 'bogus'"),
    (["controller", "--law", "nope"], "unknown law 'nope'"),
    (["controller"], "--law"),
    (["run", "motor_loss_hover", "--fdi", "bogus"], "--fdi: unknown mode 'bogus'"),
    (["controller", "--law", "smc", "--fdi", "on"], "--fdi: unknown mode 'on'"),
    (["controller", "--law", "smc", "--fdi", "on", "--px4", "tcp:127.0.0.1:1"], "--fdi"),
    (["vehicle", "--resend-timeout-s", "9999"], "--resend-timeout-s must be in"),
    (["fault", "--motor", "7", "--loss", "0.2"], "--motor must be 1..4"),
    (["fault", "--loss", "1.5"], "--loss must be in [0, 1]"),
    (["campaign", "--workers", "0", "smoke"], "--workers"),
    (["campaign", "run", "smoke", "--limit", "x"], "--limit"),
    (["campaign", "report"], "DB"),
    (["report", "--figures"], "--figures"),
    (["nosuchcommand"], "invalid choice"),
]


@pytest.mark.parametrize("argv,needle", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_values_are_one_line_with_exit_2(capsys, argv, needle):
    code, out, err = _main(capsys, *argv)
    assert code == 2, (code, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert needle in lines[0] and lines[0].startswith("quadftc"), lines[0]


def _parse(*argv):
    argv = list(argv)
    ap = cli.build_parser(argv[0])
    hook = getattr(sys.modules[cli.COMMANDS[argv[0]][0]], "argv_hook", None)
    return ap.parse_args(hook(argv) if hook else argv)


def test_campaign_actions_and_the_implied_run():
    from quadftc_sitl.campaign import cli as ccli
    for argv in (["campaign", "smoke"], ["campaign", "--workers", "2", "smoke"],
                 ["campaign", "run", "smoke", "--workers", "2"]):
        a = _parse(*argv)
        assert a.func is ccli.run_main and a.spec == "smoke", argv
    assert _parse("campaign", "--workers", "2", "smoke").workers == 2
    assert _parse("campaign", "report", "x.db").func is ccli.report_main
    assert _parse("campaign", "export", "x.db", "--csv", "d").func is ccli.export_main


def test_old_spellings_still_parse_as_the_new_ones():
    a = _parse("compare", "--laws", "smc", "asmc")
    b = _parse("compare", "--law", "smc,asmc")
    c = _parse("compare", "--law", "smc", "--law", "asmc")
    assert a.law == b.law == c.law == ["smc", "asmc"]
    assert _parse("compare").law == ["all"]
    assert _parse("run", "--timeout-ms", "30").resend_timeout_s == pytest.approx(0.03)
    assert _parse("run", "--resend-timeout-s", "0.03").resend_timeout_s == pytest.approx(0.03)
    assert _parse("vehicle", "--ctl-timeout-ms", "250").ctl_timeout_s == pytest.approx(0.25)
    assert _parse("controller", "--law", "smc",
                  "--vehicle-timeout-ms", "800").vehicle_timeout_s == pytest.approx(0.8)
    assert _parse("fault", "--timeout", "2", "--clear").timeout_s == 2.0
    assert _parse("campaign", "smoke", "--scheduler-timeout", "3").scheduler_timeout_s == 3.0
    from quadftc_sitl.cliargs import scenario_of
    assert scenario_of(_parse("vehicle", "--scenario", "nominal")) == "nominal"
    assert scenario_of(_parse("vehicle", "nominal")) == "nominal"
    assert scenario_of(_parse("lemma1"), "nominal") == "nominal"


# -- docs/cli.md's tables are the parsers' --------------------------------------------------

def _tables(text: str) -> list[list[list[str]]]:
    tables, cur = [], None
    for line in text.splitlines():
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if set("".join(cells)) <= set("-: "):
                continue
            if cur is None:
                cur = []
                tables.append(cur)
            cur.append(cells)
        else:
            cur = None
    return tables


def test_docs_cli_tables_match_the_parsers():
    tables = _tables((ROOT / "docs" / "cli.md").read_text(encoding="utf-8"))
    matrix = next(t for t in tables if t[0][0] == "command" and len(t[0]) > 3)
    full = next(t for t in tables if t[0] == ["command", "every flag and argument"])
    parsers = {" ".join(p): set(cli.visible_options(par)) for p, par in cli.command_parsers()
               if cli.visible_options(par)}
    flags = [c.strip("`") for c in matrix[0][1:]]
    assert {r[0] for r in matrix[1:]} == set(parsers), "docs/cli.md flag table: commands"
    for row in matrix[1:]:
        for flag, cell in zip(flags, row[1:]):
            assert (cell == "x") == (flag in parsers[row[0]]), \
                f"docs/cli.md flag table: {row[0]} x {flag} says {cell!r}"
    assert {r[0] for r in full[1:]} == set(parsers)
    for cmd, cell in full[1:]:
        assert set(re.findall(r"`([^`]+)`", cell)) == parsers[cmd], \
            f"docs/cli.md: the flags of '{cmd}' differ from its parser"
    # a shared flag means one thing: its help text names the same unit/kind in each command
    for path, par in cli.command_parsers():
        for a in par._actions:
            if any(o.endswith("-timeout-s") for o in a.option_strings):
                assert a.metavar == "S", (path, a.option_strings)


def test_readme_flag_table_matches_the_parsers():
    """The README's table of shared flags: each flag with its value's name is what every parser
    that shows it takes (``--out DIR`` is a DIR everywhere, ``--quiet`` takes no value), and it
    names every shared flag of docs/cli.md's flag table (which the test above holds to the
    parsers), so neither can drift."""
    readme = _tables((ROOT / "README.md").read_text(encoding="utf-8"))
    table = next(t for t in readme if t[0] == ["what", "flag"])
    tokens = [tok for _what, cell in table[1:] for tok in re.findall(r"`([^`]+)`", cell)
              if tok.startswith("-") or tok.isupper()]   # not `all`, not a command's name
    said = {}
    for tok in tokens:
        for part in tok.split("/"):   # -o/--output FILE
            flag, _, value = part.partition(" ")
            said[flag] = value or (said.get(flag) if flag != part else None)
    said["-o"] = said["--output"]
    actions: dict[str, list] = {}
    for path, par in cli.command_parsers():
        for a in par._actions:
            if a.help == argparse.SUPPRESS or isinstance(a, (argparse._HelpAction,
                                                              argparse._SubParsersAction)):
                continue
            for name in a.option_strings or [a.metavar]:
                actions.setdefault(name, []).append((" ".join(path), a))
    for flag, value in said.items():
        assert flag in actions, f"README flag table: {flag} is no command's"
        for cmd, a in actions[flag]:
            if not a.option_strings:   # a positional: its name is the flag
                continue
            if value is None:
                assert a.nargs == 0, f"README says {flag} takes no value; {cmd}'s does"
            else:   # LAW[,LAW]: a command taking exactly one says LAW
                assert a.metavar == value or value.startswith(f"{a.metavar}["), \
                    f"README says {flag} {value}; {cmd} says {a.metavar}"
    docs = _tables((ROOT / "docs" / "cli.md").read_text(encoding="utf-8"))
    matrix = next(t for t in docs if t[0][0] == "command" and len(t[0]) > 3)
    shared = {c.strip("`") for c in matrix[0][1:]}
    assert shared <= set(said), f"README flag table misses {sorted(shared - set(said))}"
