"""The benchmarks' report writer (benchmarks/_report.py): sections of benchmarks/README.md
replaced between their markers, the JSON record of a run, the machine's description; and the
committed README and results agree with each other."""

import datetime
import importlib.util
import json
import pathlib
import re
import shlex
import threading

import pytest

import xrayjax

ROOT = pathlib.Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location(
    "benchmarks_report", ROOT / "benchmarks" / "_report.py"
)
report = importlib.util.module_from_spec(spec)
spec.loader.exec_module(report)

DOC = """# Title

intro

<!-- a: written by benchmarks/a.py -->
old a
<!-- /a -->

middle

<!-- b-2: written by benchmarks/b.py -->
old b
<!-- /b-2 -->
"""


def _cells(line: str) -> list[str]:
    """The cells of a Markdown table line, splitting at unescaped bars."""
    parts = re.split(r"(?<!\\)\|", line.strip())[1:-1]
    return [p.strip().replace("\\|", "|") for p in parts]


def test_replace_section_replaces_only_its_own_section():
    out = report.replace_section(DOC, "a", "benchmarks/a.py", "new a\n\nsecond line")
    assert out == DOC.replace("old a", "new a\n\nsecond line")
    # the other section and the text between are kept; replacing again is idempotent
    assert report.replace_section(out, "a", "benchmarks/a.py", "new a\n\nsecond line") == out
    out = report.replace_section(out, "b-2", "benchmarks/b.py", "new b")
    assert out.count("old") == 0 and "middle" in out and out.startswith("# Title\n\nintro\n")
    # the script named in the marker may change; there is still one section
    out = report.replace_section(out, "a", "benchmarks/other.py", "x")
    assert (
        out.count("<!-- a: written by") == 1 and "<!-- a: written by benchmarks/other.py -->" in out
    )


def test_replace_section_appends_a_new_section():
    out = report.replace_section("# Title\n\nintro\n\n\n", "c", "benchmarks/c.py", "body c\n")
    assert (
        out == "# Title\n\nintro\n\n<!-- c: written by benchmarks/c.py -->\nbody c\n<!-- /c -->\n"
    )
    # a name that is a prefix of another is a section of its own
    out = report.replace_section(DOC, "b", "benchmarks/b.py", "body")
    assert "old b" in out and out.endswith(
        "<!-- b: written by benchmarks/b.py -->\nbody\n<!-- /b -->\n"
    )


@pytest.mark.parametrize(
    "document",
    [
        "<!-- a: written by x -->\nno end\n",
        "no start\n<!-- /a -->\n",
        "<!-- /a -->\n<!-- a: written by x -->\n",
        "<!-- a: written by x -->\n<!-- /a -->\n<!-- a: written by x -->\n<!-- /a -->\n",
    ],
)
def test_replace_section_refuses_a_damaged_document(document):
    with pytest.raises(ValueError, match=r"document: expected one '<!-- a: written by"):
        report.replace_section(document, "a", "x", "body")


def test_replace_section_bad_arguments():
    with pytest.raises(ValueError, match="name: expected lower-case"):
        report.replace_section(DOC, "A b", "x", "body")
    with pytest.raises(ValueError, match="body: must not hold the markers"):
        report.replace_section(DOC, "a", "x", "text\n<!-- /a -->\n")
    with pytest.raises(ValueError, match="name: expected lower-case"):
        report.Report("-x", "t", "d", small=True)


def test_markdown_table_round_trip():
    columns = ["task", "a|b"]
    rows = [["x | y", 1.5], ["line\nbreak", ""]]
    lines = report.markdown_table(columns, rows).splitlines()
    assert len(lines) == 4 and lines[1] == "|---|---|"
    assert _cells(lines[0]) == columns
    assert _cells(lines[2]) == ["x | y", "1.5"]
    assert _cells(lines[3]) == ["line break", ""]
    with pytest.raises(ValueError, match=r"rows\[1\]: expected 2 cells"):
        report.markdown_table(columns, [["a", "b"], ["c"]])
    with pytest.raises(ValueError, match="columns: expected at least one"):
        report.markdown_table([], [])


def test_cpu_model():
    x86 = "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC 7B13 64-Core  \n"
    assert report.cpu_model(x86) == "AMD EPYC 7B13 64-Core"
    arm = "processor\t: 0\nBogoMIPS\t: 50.00\nHardware\t: BCM2835\n"
    assert report.cpu_model(arm) == "BCM2835"
    fallback = report.cpu_model("")
    assert isinstance(fallback, str) and fallback


def test_command_line_names_the_script_relative_to_the_repository():
    script = str(ROOT / "benchmarks" / "geometry.py")
    line = report.command_line([script, "--small", "--recipe", "a b.toml"])
    assert line == "python benchmarks/geometry.py --small --recipe 'a b.toml'"
    assert shlex.split(line)[4] == "a b.toml"
    # outside the repository: the file name only (no machine path)
    assert report.command_line(["/elsewhere/run.py"]) == "python run.py"


def _filled(name, small=False, argv=None):
    r = report.Report(name, f"Title {name}", "What is measured.", small, argv=argv)
    r.settings["Data"] = "twin images"
    r.table(None, ["task", "ratio"], [["baseline", "1"], ["fast", "2.0x"]])
    r.table("Second:", ["x"], [["y"]])
    r.note("A note.")
    r.figures["fast"] = {"ratio": 2.0}
    return r


def test_report_writes_its_section_and_record(tmp_path, capsys):
    readme, results = tmp_path / "README.md", tmp_path / "results"
    argv = [str(ROOT / "benchmarks" / "geometry.py"), "--small"]
    before = datetime.datetime.now(datetime.UTC)
    body = _filled("geometry", small=True, argv=argv).write(readme=readme, results=results)
    text = readme.read_text()
    assert text.startswith(report.INTRODUCTION)
    start = "<!-- geometry: written by benchmarks/geometry.py -->\n"
    assert text.count(start) == 1 and text.endswith(f"{start}{body}\n<!-- /geometry -->\n")
    assert "`python benchmarks/geometry.py --small`, quick run (`--small`)" in body
    assert str(tmp_path) not in text and str(ROOT) not in text
    lines = body.splitlines()
    assert lines[0] == "## Title geometry"
    i = lines.index("| task | ratio |")
    assert [_cells(x) for x in lines[i + 2 : i + 4]] == [["baseline", "1"], ["fast", "2.0x"]]
    assert "Second:" in lines and "A note." in lines and "- Data: twin images" in lines
    versions = xrayjax.package_versions()
    assert f"xrayjax {versions['xrayjax']}, jax {versions['jax']}" in body

    record = json.loads((results / "geometry.json").read_text())
    assert record["name"] == "geometry" and record["run"] == "small"
    assert record["command"] == "python benchmarks/geometry.py --small"
    assert record["package_versions"] == versions
    assert record["figures"] == {"fast": {"ratio": 2.0}}
    assert record["tables"][0]["rows"] == [["baseline", "1"], ["fast", "2.0x"]]
    assert record["machine"]["cores"] >= 1 and record["machine"]["cpu"]
    for when in ("before", "after"):
        load = record["load_average"][when]
        assert len(load) == 3 and all(v >= 0 for v in load)
    date = datetime.datetime.fromisoformat(record["date"])
    assert before - datetime.timedelta(seconds=2) <= date <= datetime.datetime.now(datetime.UTC)
    load = " / ".join(f"{v:.2f}" for v in record["load_average"]["before"])
    assert f"- Load average (1 / 5 / 15 min): {load} before" in body

    # another section is added after it, then a rerun replaces the first in place
    _filled("twin").write(readme=readme, results=results)
    _filled("geometry", argv=argv[:1]).write(readme=readme, results=results)
    text = readme.read_text()
    assert text.count(start) == 1 and text.index(start) < text.index("<!-- twin: written")
    first = text.split(start)[1].split("<!-- /geometry -->")[0]
    assert "full run" in first and "quick run" not in first
    assert json.loads((results / "geometry.json").read_text())["run"] == "full"


def test_report_without_writing_leaves_the_files(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text("# Mine\n")
    body = _filled("active").write(False, readme=readme, results=tmp_path / "results")
    assert readme.read_text() == "# Mine\n" and not (tmp_path / "results").exists()
    assert body in capsys.readouterr().out


def test_reports_finishing_together_keep_every_section(tmp_path, capsys):
    readme, results = tmp_path / "README.md", tmp_path / "results"
    reports = [_filled(f"s{i}") for i in range(8)]
    threads = [
        threading.Thread(target=r.write, kwargs=dict(readme=readme, results=results))
        for r in reports
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    text = readme.read_text()
    for i in range(8):
        assert text.count(f"<!-- s{i}: written by") == 1 and f"<!-- /s{i} -->" in text


def test_the_committed_readme_and_results_agree():
    """benchmarks/README.md: the fixed introduction, then sections written by the scripts,
    each with its JSON record in benchmarks/results/ (same command line)."""
    text = (ROOT / "benchmarks" / "README.md").read_text()
    assert text.startswith(report.INTRODUCTION)
    names = re.findall(r"^<!-- ([a-z][a-z0-9-]*): written by (benchmarks/\w+\.py) -->$", text, re.M)
    assert {"geometry", "detection", "calibration", "twin", "active"} <= {n for n, _ in names}
    for name, script in names:
        section = text.split(f"<!-- {name}: written by {script} -->\n")[1].split(
            f"<!-- /{name} -->"
        )[0]
        record = json.loads((ROOT / "benchmarks" / "results" / f"{name}.json").read_text())
        assert record["script"] == script
        assert f"- Run: `{record['command']}`" in section
        assert f"- Figures: `benchmarks/results/{name}.json`" in section
