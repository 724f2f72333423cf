"""`xrayjax repro`: regenerate the results of `paper_repro/` (tables and figures)."""

import argparse
import os
import pathlib
import runpy

from ._checks import UsageError

NAME = "repro"
HELP = "regenerate the paper's tables and figures (paper_repro/ scripts) into paper_repro/results/"

# Script, what it reproduces, whether it needs GDXray.
SCRIPTS = (
    (
        "aism_gdxray",
        "Tables 3/4 on GDXray: AISM single-view detection (revolver, pistols, razor blades)",
        True,
    ),
    ("aism_twin", "Tables 3/4 on the twin: AISM at good and bad poses", False),
    ("active_twin", "Table 1 and Figs. 10/12 on the twin: Q matrix, strategies, d0/d1", False),
    ("table1", "Tables 1/2 from the paper's state graph: Q (eq. 3), next best views, eta", False),
    (
        "paper_experiment",
        "Tables 3/4 and Figs. 10/12 by the paper's protocol on twin recorded sequences",
        False,
    ),
)


def paper_repro_dir() -> pathlib.Path:
    """The `paper_repro/` folder of the source tree this package runs from."""
    return pathlib.Path(__file__).resolve().parents[2] / "paper_repro"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--small", action="store_true", help="the scripts' quick runs")
    parser.add_argument(
        "--only", nargs="+", default=None, metavar="NAME", help="run only these scripts"
    )
    parser.add_argument("--list", action="store_true", help="list the scripts and exit")


def run(args: argparse.Namespace) -> int:
    names = [s[0] for s in SCRIPTS]
    if args.list:
        for name, what, gdxray in SCRIPTS:
            print(f"{name:12s} {what}{' (needs GDXray)' if gdxray else ''}")
        return 0
    chosen = names if args.only is None else args.only
    unknown = sorted(set(chosen) - set(names))
    if unknown:
        raise UsageError("--only", f"unknown script(s) {unknown}; expected names from {names}")
    folder = paper_repro_dir()
    if not folder.is_dir():
        raise FileNotFoundError(
            f"paper_repro/ not found next to the installed package ({folder}); "
            "run from a source checkout (pip install -e .)"
        )
    have_gdxray = (
        bool(os.environ.get("XRAYJAX_GDXRAY"))
        and pathlib.Path(os.environ["XRAYJAX_GDXRAY"]).is_dir()
    )
    for name, what, gdxray in SCRIPTS:
        if name not in chosen:
            continue
        if gdxray and not have_gdxray:
            print(f"{name}: skipped, set XRAYJAX_GDXRAY to a GDXray root to run it")
            continue
        print(f"{name}: {what}", flush=True)
        module = runpy.run_path(str(folder / f"{name}.py"), run_name=f"paper_repro_{name}")
        code = module["main"](["--small"] if args.small else [])
        if code:
            return int(code)
    return 0
