"""The `xrayjax` command: subcommand discovery and `xrayjax info`."""

import re
import subprocess
import sys
from importlib.metadata import entry_points

import jax
import pytest

from xrayjax import __version__
from xrayjax.cli import main


def test_info_reports_version_backend_float64_and_gdxray(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("XRAYJAX_GDXRAY", str(tmp_path))
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert f"xrayjax {__version__}" in out
    assert f"backend {jax.default_backend()}" in out
    assert "float64: on" in out  # the test configuration switches it on
    assert f"GDXray: found at {tmp_path}" in out


def test_info_says_when_gdxray_is_missing(capsys, tmp_path, monkeypatch):
    missing = tmp_path / "nowhere"
    monkeypatch.setenv("XRAYJAX_GDXRAY", str(missing))
    assert main(["info"]) == 0
    assert f"GDXray: not found at {missing}" in capsys.readouterr().out


def test_every_subcommand_is_registered(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    listing = capsys.readouterr().out.split("COMMAND\n", 2)[-1]
    names = re.findall(r"^ {4}(\w+)", listing, re.MULTILINE)
    assert {"info", "repro", "simulate"} <= set(names)
    for name in names:
        with pytest.raises(SystemExit) as info:
            main([name, "--help"])
        assert info.value.code == 0
        usage, description = capsys.readouterr().out.split("\n\n")[:2]
        assert usage.startswith(f"usage: xrayjax {name}") and description.strip(), name


def test_no_subcommand_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def test_unknown_subcommand_is_an_error():
    with pytest.raises(SystemExit) as info:
        main(["no-such-command"])
    assert info.value.code == 2


def test_console_script_entry_point_runs():
    (script,) = entry_points(group="console_scripts", name="xrayjax")
    module, function = script.value.split(":")
    code = f"import sys; from {module} import {function}; sys.exit({function}())"
    result = subprocess.run(
        [sys.executable, "-c", code, "--version"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0
    assert __version__ in result.stdout
