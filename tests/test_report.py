"""The submission build: report.toml handling, and the PDF itself checked with poppler's tools."""

import re
import subprocess
from pathlib import Path

import pytest

from hw4lib.cli import main
from hw4lib.report import build_report, read_settings

ROOT = Path(__file__).resolve().parents[1]
NEEDS_TEX = pytest.mark.needs("xelatex", "pdftotext")  # make system-deps


def test_missing_settings_file_gives_placeholders(tmp_path):
    settings = read_settings(tmp_path / "absent.toml")
    assert settings.name == "" and settings.collaboration == {}


@pytest.mark.parametrize("text, message", [
    ("[student\nname = 'x'", "not valid TOML"),
    ("[student]\nname = 3", "student.name must be text in quotes, got 3"),
    ("[collaboration]\n'1d' = 'Bob'", "unknown field collaboration.1d"),
    ("[grades]\nwanted = 'A'", "unknown section [grades]"),
    ("student = 'x'", "student must be a [student] table"),
])
def test_bad_report_toml_one_line_exit_2_nothing_written(tmp_path, capsys, text, message):
    bad = tmp_path / "report.toml"
    bad.write_text(text)
    out_dir = tmp_path / "build"
    assert main(["report", "--settings", str(bad), "--out-dir", str(out_dir)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not out_dir.exists()


def pdf_text(pdf):
    return subprocess.run(["pdftotext", "-layout", str(pdf), "-"], capture_output=True, text=True, check=True).stdout


@NEEDS_TEX
def test_pdf_has_every_section_figures_and_statements(executed_notebooks, tmp_path):
    out_dir, notebooks = executed_notebooks
    settings = tmp_path / "report.toml"
    settings.write_text('[student]\nname = "Ada Lovelace"\n[collaboration]\n"1a" = "none"\n'
                        '"2.3" = "discussed target smoothing with Charles Babbage"\n'
                        '[survey]\nanswer = "More proofs."\n')
    result = build_report(out_dir, settings, execute=False)
    text = pdf_text(result.pdf)
    for heading in ("Problem 1(a)", "Problem 1(b)", "Problem 1(c)", "2.2", "DDPG", "2.3", "TD3", "3 Survey",
                    "Use of language models"):
        assert heading in text, heading
    assert "Ada Lovelace" in text and "Charles Babbage" in text and "More proofs." in text
    assert "TO FILL IN" in text  # the fields left empty are marked, not silently blank
    # the answers in the handout's order, then the appendix (after the contents, which end with its entry)
    body = text[text.index("Appendix", text.index("Contents")) + len("Appendix"):]
    order = ["Problem 1(a)", "Numerical checks in brief", "2.1 Environment", "How to read the numbers", "2.2 DDPG",
             "2.3 TD3", "3 Survey", "Collaboration and use of language models", "Appendix",
             "numerical checks in full", "2.2 DDPG: details", "Algorithm 1 in the code", "2.3 TD3: details",
             "Algorithm 2 in the code"]
    at = [body.find(heading) for heading in order]
    assert -1 not in at and at == sorted(at), dict(zip(order, at))
    # no plumbing: no build timings or backends, no path of the checkout that built it
    for plumbing in ("offscreen rendering backend", "notebook executed in", "checks ran in", str(ROOT)):
        assert plumbing not in text, plumbing
    # smoke runs: no ablation arm, no peer beside them, so no passage about either
    for absent in ("Which actor explores", "Against a peer", "Ablations: the defaults", "no arm", "no peer"):
        assert absent not in text, absent
    assert result.widest_overfull_pt <= 10.0, result.widest_overfull_pt
    assert result.missing_characters == []
    assert not re.search(r"\$[^$\n]{1,80}\$", text), "raw $...$ math left in the PDF"
    images = subprocess.run(["pdfimages", "-list", str(result.pdf)], capture_output=True, text=True, check=True)
    n_images = len(images.stdout.splitlines()) - 2  # two header lines
    n_png = sum("image/png" in o.get("data", {}) for nb, _ in notebooks.values()
                for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert n_images >= n_png >= 8, (n_images, n_png)
    assert result.code.exists()
