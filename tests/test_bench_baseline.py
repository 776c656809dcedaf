"""``warp-rsph bench --baseline CHECKOUT``: the baseline's rows come from that checkout's own process, whatever the
working folder; a checkout that is not one, or a baseline that fails, is one error line."""

import argparse
from pathlib import Path

import pytest

from warp_rsph.bench import BaselineError, baseline_rows
from warp_rsph.cli import main

ROOT = Path(__file__).resolve().parents[1]

FAKE_ROW = "| cpu (CPU) | 2 | 16x16 | 256 | lattice | scatter | float64 | rk2 | 123.456 | 2.074e+03 |"


def fake_checkout(folder: Path, body: str) -> Path:
    """A checkout whose ``warp_rsph.cli.main(argv)`` runs ``body`` (argv in scope)."""
    pkg = folder / "warp_rsph"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    lines = "".join(f"    {ln}\n" for ln in body.splitlines())
    (pkg / "cli.py").write_text(f"import sys\n\n\ndef main(argv):\n{lines}")
    return folder


def bench_args(checkout: Path, *extra: str) -> argparse.Namespace:
    argv = ["bench", "--device", "cpu", "--dim", "2", "--cells", "16", "--neighbours", "lattice", *extra]
    return argparse.Namespace(baseline=str(checkout), argv=[*argv, "--baseline", str(checkout)])


def test_the_baseline_rows_come_from_the_baseline_checkout(tmp_path, monkeypatch, capsys):
    """Run from the repository root (where ``python -c`` would find this checkout's warp_rsph first), the rows are
    the fake checkout's, and it got the bench's arguments without --baseline."""
    seen = tmp_path / "argv.txt"
    base = fake_checkout(tmp_path / "base", f"open({str(seen)!r}, 'w').write(' '.join(argv))\n"
                                            f"print({FAKE_ROW!r})\nreturn 0")  # fmt: skip
    monkeypatch.chdir(ROOT)
    rows = baseline_rows(bench_args(base))
    assert rows == {(2, "16x16", "lattice", "scatter", "float64", "rk2"): 123.456}
    assert seen.read_text() == "bench --device cpu --dim 2 --cells 16 --neighbours lattice"
    assert FAKE_ROW in capsys.readouterr().out


def test_a_package_found_before_the_checkout_is_refused(tmp_path, monkeypatch):
    """A warp_rsph that shadows the checkout's (here one that a sitecustomize imports at start-up) is refused."""
    other = fake_checkout(tmp_path / "other", f"print({FAKE_ROW!r})\nreturn 0")
    base = fake_checkout(tmp_path / "base", f"print({FAKE_ROW!r})\nreturn 0")
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(f"import sys\nsys.path.insert(0, {str(other)!r})\nimport warp_rsph\n"
                                            "del sys.path[0]\n")  # fmt: skip
    monkeypatch.setenv("PYTHONPATH", str(site))
    with pytest.raises(BaselineError, match=r"its process imported warp_rsph from .*other/warp_rsph, not from"):
        baseline_rows(bench_args(base))


def test_a_folder_without_the_package_is_one_line_and_exit_2(tmp_path, capsys):
    code = main(["bench", "--device", "cpu", "--baseline", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert err.strip().splitlines() == [f"warp-rsph: error: --baseline {tmp_path}: not a checkout of the code (no "
                                        f"warp_rsph/__init__.py in {tmp_path.resolve()})"]  # fmt: skip


@pytest.mark.parametrize("body, why", [
    ("raise RuntimeError('the baseline broke')", "exited with status 1 (RuntimeError: the baseline broke)"),
    ("sys.stderr.write('usage: warp-rsph bench\\nerror: unrecognized arguments: --neighbours lattice\\n')\nreturn 2",
     "exited with status 2 (error: unrecognized arguments: --neighbours lattice)"),
    ("print('no table')\nreturn 0", "printed no bench table"),
])  # fmt: skip
def test_a_failing_baseline_shows_its_stderr_and_one_line(tmp_path, capsys, body, why):
    base = fake_checkout(tmp_path / "base", body)
    assert baseline_rows(bench_args(base)) is None
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("warp-rsph: error")]
    assert lines == [f"warp-rsph: error: --baseline {base}: its bench {why}; no before/after table"]
    assert "CalledProcessError" not in err
    if "status" in why:  # the end of the baseline's own stderr comes first
        assert err.index(why.split("(")[1].rstrip(")")) < err.index("warp-rsph: error")


def test_the_bench_goes_on_without_the_comparison_and_exits_1(tmp_path, capsys):
    base = fake_checkout(tmp_path / "base", "raise SystemExit(1)")
    code = main(["bench", "--device", "cpu", "--dim", "2", "--cells", "8", "--neighbours", "lattice", "--repeats", "1",
                 "--steps", "1", "--baseline", str(base)])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 1
    assert "| cpu (CPU) | 2 | 8x8 | 64 | lattice |" in out and "before / after" not in out
    assert [ln for ln in err.splitlines() if ln.startswith("warp-rsph: error")] == [
        f"warp-rsph: error: --baseline {base}: its bench exited with status 1; no before/after table"]

