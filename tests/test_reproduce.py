"""A reduced reproduction (2 seeds, a few hundred episodes) through the whole pipeline."""

import csv
import json
from pathlib import Path

import matplotlib.image as mpimg
import pytest

from gvdn.cli.reproduce_paper import main
from gvdn.reproduce import COLUMNS


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    code = main(["--out", str(out), "--seeds", "2", "--episodes", "150", "--test-every", "50",
                 "--buffer-size", "5000", "--quiet"])
    assert code == 0
    return out


@pytest.mark.slow
def test_table_is_written_and_parses(reproduction):
    table = json.loads((reproduction / "table1.json").read_text())
    assert [c["column"] for c in table["columns"]] == [c.name for c in COLUMNS]
    fig2i = table["columns"][-1]
    assert fig2i["optimum"]["order"] == ["yellow", "blue", "green", "red"]
    assert fig2i["paper_mean"] == [3.43, 3.61, 3.54, 4.34] and len(fig2i["per_seed"]) == 2
    assert table["seconds"] > 0
    rows = list(csv.DictReader((reproduction / "table1.csv").open()))
    assert len(rows) == sum(len(c.paper) + 1 for c in COLUMNS)
    vdn2_red = next(r for r in rows if r["column"] == "VDN-2" and r["agent"] == "red")
    assert float(vdn2_red["paper_mean"]) == 4.10
    md = (reproduction / "table1.md").read_text()
    assert "| red ours (paper) |" in md and "exact optimum order" in md
    orders = list(csv.DictReader((reproduction / "orders.csv").open()))
    assert len(orders) == 2 * len(COLUMNS)


@pytest.mark.slow
def test_figures_are_images(reproduction):
    for name, panels in (("fig3", 3), ("fig4", 4), ("fig5", 2)):
        image = mpimg.imread(reproduction / f"{name}.png")
        assert image.ndim == 3 and image.shape[1] > 300 * panels


@pytest.mark.slow
def test_report_only_rebuilds_and_a_second_run_needs_resume(reproduction, capsys):
    assert main(["--out", str(reproduction), "--seeds", "2", "--episodes", "150", "--test-every", "50",
                   "--buffer-size", "5000", "--report-only", "--quiet"]) == 0
    assert main(["--out", str(reproduction), "--seeds", "2", "--episodes", "150", "--quiet"]) == 2
    assert "--resume" in capsys.readouterr().err


@pytest.mark.slow
def test_a_corrupted_group_checkpoint_is_one_error_line(tmp_path, capsys):
    args = ["--out", str(tmp_path), "--seeds", "1", "--episodes", "20", "--test-every", "10", "--quiet"]
    assert main(args) == 0
    (tmp_path / "agents-2" / "summary.json").unlink()
    (tmp_path / "agents-2" / "checkpoint.npz").write_bytes(b"garbage")
    assert main([*args, "--resume"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "corrupted" in lines[0]


def test_resume_of_a_missing_reproduction_is_refused(tmp_path, capsys):
    typo = tmp_path / "no-such-folder"
    assert main(["--out", str(typo), "--resume", "--seeds", "1", "--episodes", "20", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: nothing to resume in")
    assert not typo.exists()


def test_the_default_output_is_not_the_committed_reproduction(tmp_path, monkeypatch, capsys):
    from gvdn.cli.reproduce_paper import build_parser

    assert build_parser().parse_args([]).out == Path("runs/paper")
    monkeypatch.chdir(tmp_path)  # a fresh checkout: nothing to report or resume under runs/paper
    assert main(["--report-only"]) == 2
    assert capsys.readouterr().err == "error: nothing to report in runs/paper (no such folder)\n"


@pytest.mark.slow
def test_the_committed_reproduction_rebuilds_to_the_committed_tables(tmp_path):
    """results/paper holds each group's config, metrics and final policies: --report-only rebuilds its tables."""
    import shutil

    committed = Path(__file__).resolve().parents[1] / "results" / "paper"
    copy = shutil.copytree(committed, tmp_path / "paper")
    for name in ("table1.json", "table1.csv", "table1.md", "orders.csv"):
        (copy / name).unlink()
    assert main(["--out", str(copy), "--report-only", "--quiet"]) == 0
    for name in ("table1.json", "table1.csv", "table1.md", "orders.csv"):
        assert (copy / name).read_bytes() == (committed / name).read_bytes(), name
