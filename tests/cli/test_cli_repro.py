"""`xrayjax repro`: its script list matches paper_repro/, and its error paths."""

import pathlib
import shutil
import subprocess
import sys

import xrayjax
from xrayjax.cli import main

PAPER_REPRO = pathlib.Path(__file__).resolve().parents[2] / "paper_repro"


def test_every_listed_script_exists_and_has_main(capsys):
    assert main(["repro", "--list"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert {"aism_gdxray", "aism_twin", "active_twin"} <= set(listed)
    for name in listed:
        text = (PAPER_REPRO / f"{name}.py").read_text()
        assert "def main(argv" in text and "--small" in text


def test_unknown_script_and_missing_folder(capsys, tmp_path):
    assert main(["repro", "--only", "table9"]) == 2
    assert "unknown script(s) ['table9']" in capsys.readouterr().err
    # the package installed without the source tree around it: no paper_repro/ to run
    package = pathlib.Path(xrayjax.__file__).parent
    shutil.copytree(package, tmp_path / "site" / "xrayjax", ignore=shutil.ignore_patterns("*.pyc"))
    code = "import sys; from xrayjax.cli import main; sys.exit(main(sys.argv[1:]))"
    result = subprocess.run(
        [sys.executable, "-c", code, "repro", "--only", "active_twin"],
        cwd=tmp_path / "site",
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 2, result.stderr
    assert "paper_repro/ not found" in result.stderr


def test_gdxray_script_skipped_without_data(capsys, monkeypatch):
    monkeypatch.delenv("XRAYJAX_GDXRAY", raising=False)
    assert main(["repro", "--only", "aism_gdxray"]) == 0
    assert "aism_gdxray: skipped, set XRAYJAX_GDXRAY" in capsys.readouterr().out
