"""benchmarks/roofline.py: ncu's raw CSV (a header line, a units line, one line per launch, every field quoted) read
into per-kernel times, DRAM bytes, FP32 flops (fadd + fmul + 2 ffma), fractions of the peaks and the bound, checked
against values computed by hand; a missing metric is named; --profile prints the ncu command of --run CASE (CPU,
no Warp; well under a second)."""

import shlex
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
import roofline  # noqa: E402

IDS = ["ID", "Process ID", "Process Name", "Host Name", "Kernel Name", "Context", "Stream", "Block Size", "Grid Size",
       "Device", "CC"]  # fmt: skip
UNITS = {roofline.TIME: "nsecond", roofline.DRAM_READ: "byte", roofline.DRAM_WRITE: "byte", roofline.FADD: "inst",
         roofline.FMUL: "inst", roofline.FFMA: "inst", roofline.DRAM_PEAK_PER_CYCLE: "byte/cycle",
         roofline.DRAM_CLOCK: "cycle/second", roofline.FFMA_PEAK_PER_CYCLE: "inst/cycle",
         roofline.SM_CLOCK: "cycle/second", roofline.DRAM_SOL: "%", roofline.SM_SOL: "%"}  # fmt: skip
MOMENTUM = "sph_kernels__locals__eval_momentum_rhs_218561a2_cuda_kernel_forward"
STAGE = "integrate_kernels__locals__rk_stage_update_0badc0de_cuda_kernel_forward"
CLEAR = "remesh_kernels__locals__remesh_clear_12345678_cuda_kernel_forward"
# per launch: kernel, time [ns], DRAM read, write [byte], fadd, fmul, ffma [inst], ncu's DRAM and SM SOL [%]
LAUNCHES = [
    (MOMENTUM, "1,000,000", "400,000,000", "100,000,000", "2,000,000,000", "1,000,000,000", "20,000,000,000", "20",
     "70"),
    (STAGE, "500,000", "600,000,000", "400,000,000", "100,000,000", "100,000,000", "100,000,000", "80", "10"),
    (MOMENTUM, "3,000,000", "1,000,000,000", "500,000,000", "0", "0", "30,000,000,000", "30", "50"),
    (CLEAR, "2,000,000", "100,000,000", "100,000,000", "0", "0", "500,000,000", "4", "3"),
]  # fmt: skip
PEAKS = {roofline.DRAM_PEAK_PER_CYCLE: "1,024", roofline.DRAM_CLOCK: "2,500,000,000",
         roofline.FFMA_PEAK_PER_CYCLE: "16,896", roofline.SM_CLOCK: "1,980,000,000"}  # fmt: skip
PEAK_BW = 1024 * 2.5e9  # byte/s
PEAK_FP32 = 2 * 16896 * 1.98e9  # flop/s


def quoted(fields) -> str:
    return '"' + '","'.join(fields) + '"'


def csv_text(*, drop: str | None = None, peaks: bool = True, preamble: bool = False) -> str:
    metrics = [m for m in UNITS if m != drop and (peaks or m not in PEAKS)]
    lines = ["==PROF== Connected to process 4242 (/usr/bin/python3.11)"] if preamble else []
    lines += [quoted(IDS + metrics), quoted([""] * len(IDS) + [UNITS[m] for m in metrics])]
    for i, (kernel, t, rd, wr, fadd, fmul, ffma, dram_sol, sm_sol) in enumerate(LAUNCHES):
        value = {roofline.TIME: t, roofline.DRAM_READ: rd, roofline.DRAM_WRITE: wr, roofline.FADD: fadd,
                 roofline.FMUL: fmul, roofline.FFMA: ffma, roofline.DRAM_SOL: dram_sol, roofline.SM_SOL: sm_sol,
                 **PEAKS}  # fmt: skip
        ids = [str(i), "4242", "python3.11", "127.0.0.1", kernel, "1", "7", "(256, 1, 1)", "(65536, 1, 1)", "0", "9.0"]
        lines.append(quoted(ids + [value[m] for m in metrics]))
    if preamble:
        lines.append("==PROF== Disconnected from process 4242")
    return "\n".join(lines) + "\n"


@pytest.fixture
def raw_csv(tmp_path):
    def write(**kw) -> Path:
        path = tmp_path / "roofline.csv"
        path.write_text(csv_text(**kw))
        return path

    return write


def by_kernel(rows):
    return {r["kernel"]: r for r in rows}


def test_launches_are_read_in_base_units(raw_csv):
    launches = roofline.read_launches(raw_csv())
    assert [la["kernel"] for la in launches] == [MOMENTUM, STAGE, MOMENTUM, CLEAR]
    first = launches[0]
    assert first[roofline.TIME] == pytest.approx(1e-3)  # 1,000,000 ns
    assert first[roofline.DRAM_READ] == 4e8 and first[roofline.FFMA] == 2e10
    assert first[roofline.DRAM_PEAK_PER_CYCLE] == 1024 and first[roofline.SM_CLOCK] == 1.98e9


def test_each_kernel_against_hand_computed_values(raw_csv):
    rows = roofline.kernel_rows(roofline.read_launches(raw_csv()))
    assert [r["kernel"] for r in rows] == ["eval_momentum_rhs", "remesh_clear", "rk_stage_update"]  # most time first
    k = by_kernel(rows)
    m = k["eval_momentum_rhs"]  # two launches: 1 ms and 3 ms
    assert m["launches"] == 2 and m["median_s"] == pytest.approx(2e-3)
    assert m["bytes_per_launch"] == pytest.approx((5e8 + 1.5e9) / 2)
    flops = (2e9 + 1e9 + 2 * 2e10) + (0 + 0 + 2 * 3e10)  # fadd + fmul + 2 ffma
    assert m["flops_per_s"] == pytest.approx(flops / 4e-3)
    assert m["bytes_per_s"] == pytest.approx(2e9 / 4e-3)
    assert m["peak_bandwidth"] == pytest.approx(PEAK_BW) and m["peak_fp32"] == pytest.approx(PEAK_FP32)
    assert m["bandwidth_fraction"] == pytest.approx(5e11 / PEAK_BW)  # 0.195
    assert m["fp32_fraction"] == pytest.approx(flops / 4e-3 / PEAK_FP32)  # 0.385
    assert m["intensity"] == pytest.approx(flops / 2e9)
    assert m["bound"] == "compute"
    assert m["dram_sol_pct"] == pytest.approx(25.0) and m["sm_sol_pct"] == pytest.approx(60.0)
    s = k["rk_stage_update"]
    assert s["bandwidth_fraction"] == pytest.approx(1e9 / 5e-4 / PEAK_BW)  # 0.781
    assert s["fp32_fraction"] == pytest.approx(4e8 / 5e-4 / PEAK_FP32)
    assert s["bound"] == "memory"
    c = k["remesh_clear"]
    assert c["bandwidth_fraction"] == pytest.approx(2e8 / 2e-3 / PEAK_BW)  # 0.039
    assert c["fp32_fraction"] == pytest.approx(1e9 / 2e-3 / PEAK_FP32)
    assert c["bound"] == "latency"
    assert [r["share"] for r in rows] == pytest.approx([4 / 6.5, 2 / 6.5, 0.5 / 6.5])


def test_tool_lines_around_the_csv_are_skipped(raw_csv):
    plain = roofline.kernel_rows(roofline.read_launches(raw_csv()))
    wrapped = roofline.kernel_rows(roofline.read_launches(raw_csv(preamble=True)))
    assert wrapped == plain


def test_the_bound_rule():
    assert roofline.bound(0.29, 0.29) == "latency"
    assert roofline.bound(0.50, 0.40) == "memory"
    assert roofline.bound(0.20, 0.31) == "compute"
    assert roofline.bound(0.30, 0.30) == "memory"  # at the threshold, a tie goes to memory
    # under both roofs, a busy SM (ncu's SM throughput) is issue bound, an idle one latency bound
    assert roofline.bound(0.02, 0.27, 88.0) == "SM issue" and roofline.bound(0.02, 0.27, 59.9) == "latency"
    assert roofline.bound(0.50, 0.10, 88.0) == "memory"


def test_peaks_from_the_options_when_the_csv_has_none(raw_csv, capsys):
    path = raw_csv(peaks=False)
    with pytest.raises(roofline.RooflineError, match="--peak-bandwidth"):
        roofline.kernel_rows(roofline.read_launches(path))
    rows = by_kernel(roofline.kernel_rows(roofline.read_launches(path), peak_bandwidth=3.35e12, peak_fp32=67e12))
    assert rows["rk_stage_update"]["bandwidth_fraction"] == pytest.approx(2e12 / 3.35e12)
    assert rows["eval_momentum_rhs"]["fp32_fraction"] == pytest.approx(1.03e11 / 4e-3 / 67e12)
    assert rows["rk_stage_update"]["peak_bandwidth_from"] == "--peak-bandwidth"
    assert roofline.main(["--parse", str(path), "--peak-bandwidth", "3350", "--peak-fp32", "67"]) == 0
    out = capsys.readouterr().out
    assert "3350.0 GB/s (--peak-bandwidth)" in out and "67.0 TFLOP/s (--peak-fp32)" in out


def test_parse_prints_the_table(raw_csv, capsys):
    assert roofline.main(["--parse", str(raw_csv())]) == 0
    out = capsys.readouterr().out
    assert "2560.0 GB/s (ncu metrics)" in out and "66.9 TFLOP/s (ncu metrics)" in out
    line = next(ln for ln in out.splitlines() if ln.startswith("| rk_stage_update |"))
    assert line.split(" | ")[1:4] == ["1", "500.0", "7.7%"] and "| memory |" in line and "78.1%" in line


def test_a_missing_metric_is_named(raw_csv, capsys):
    path = raw_csv(drop=roofline.DRAM_WRITE)
    with pytest.raises(roofline.RooflineError, match=r"no column dram__bytes_write\.sum"):
        roofline.read_launches(path)
    assert roofline.main(["--parse", str(path)]) == 2
    assert "dram__bytes_write.sum" in capsys.readouterr().err


def test_a_file_without_the_header_is_refused(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("==PROF== Connected to process 1\n")
    with pytest.raises(roofline.RooflineError, match="no header line"):
        roofline.read_launches(path)


def test_without_units_line_the_base_units_and_a_repeated_header_is_skipped(tmp_path, raw_csv):
    plain = roofline.kernel_rows(roofline.read_launches(raw_csv()))
    lines = csv_text().splitlines()
    path = tmp_path / "x.csv"
    path.write_text("\n".join([lines[0], *lines[2:]]) + "\n")  # no units line: those of --print-units base
    assert roofline.kernel_rows(roofline.read_launches(path)) == plain
    path.write_text("\n".join([*lines[:4], *lines[:2], *lines[4:]]) + "\n")  # header and units again mid-file
    assert roofline.kernel_rows(roofline.read_launches(path)) == plain
    assert set(roofline.BASE_UNITS) == set(roofline.METRICS)


def test_units_and_numbers():
    assert roofline.unit_scale("nsecond") == 1e-9 and roofline.unit_scale("usecond") == pytest.approx(1e-6)
    # ncu 2025.3 writes the duration in "ns" even under --print-units base
    assert roofline.unit_scale("ns") == 1e-9 and roofline.unit_scale("us") == 1e-6 and roofline.unit_scale("s") == 1
    assert roofline.unit_scale("Mbyte") == 1e6 and roofline.unit_scale("msecond") == 1e-3
    assert roofline.unit_scale("cycle/nsecond") == pytest.approx(1e9) and roofline.unit_scale("Ghz") == 1e9
    assert roofline.unit_scale("%") == 1 and roofline.unit_scale("") == 1
    with pytest.raises(ValueError, match="furlong"):
        roofline.unit_scale("furlong")
    assert roofline.number("1,234,567.5") == 1234567.5 and roofline.number("n/a") is None
    assert roofline.kernel_label(MOMENTUM) == "eval_momentum_rhs"
    assert roofline.kernel_label("sph_kernels__locals__eval_divergence_218561a2") == "eval_divergence"


@pytest.mark.parametrize("case", sorted(roofline.CASES))
def test_profile_prints_the_ncu_command_of_the_run(case, capsys):
    assert roofline.main(["--profile", case]) == 0
    argv = shlex.split(capsys.readouterr().out)
    assert argv[0] == "ncu"
    joined = " ".join(argv)
    assert f"--run {case}" in joined and "benchmarks/roofline.py" in joined
    assert "--csv" in argv and argv[argv.index("--page") + 1] == "raw"
    assert argv[argv.index("--log-file") + 1] == f"roofline-{case}.csv"
    metrics = argv[argv.index("--metrics") + 1].split(",")
    assert set(roofline.REQUIRED) <= set(metrics) and roofline.DRAM_CLOCK in metrics
    with pytest.raises(SystemExit):
        roofline.main(["--profile", "no-such-case"])


STUB_NCU = """#!{python}
import sys
sys.path.insert(0, {tests!r})
import test_roofline
args = sys.argv[1:]
if args == ["--version"]:
    print("NVIDIA (R) Nsight Compute Command Line Profiler\\nVersion 2099.1.0.0 (stub)")
    sys.exit(0)
assert args[args.index("--run") - 1].endswith("benchmarks/roofline.py"), args
with open(args[args.index("--log-file") + 1], "w") as f:
    f.write(test_roofline.csv_text(preamble=True))
print("the run's own output, kept out of the CSV")
"""


def test_campaign_profiles_every_case_and_writes_the_tables(tmp_path, monkeypatch, capsys):
    ncu = tmp_path / "ncu"
    ncu.write_text(STUB_NCU.format(python=sys.executable, tests=str(ROOT / "tests")))
    ncu.chmod(0o755)
    monkeypatch.setattr(roofline, "find_ncu", lambda: str(ncu))
    out = tmp_path / "roofline-ncu"
    assert roofline.main(["--campaign", "--out", str(out), "--device", "cuda:0"]) == 0
    report = (out / "roofline.md").read_text()
    for case in roofline.CASES:
        assert f"## {case}:" in report and f"--run {case}" in report
        assert (out / f"{case}.csv").is_file() and "own output" in (out / f"{case}.log").read_text()
    assert report.count("| eval_momentum_rhs | 2 |") == len(roofline.CASES) and "Version 2099.1.0.0" in report
    monkeypatch.setattr(roofline, "find_ncu", lambda: None)
    assert roofline.main(["--campaign", "--out", str(out)]) == 2
    assert "no ncu" in capsys.readouterr().err


def test_campaign_reports_ncu_errors(tmp_path, monkeypatch, capsys):
    ncu = tmp_path / "ncu"
    ncu.write_text(f"#!{sys.executable}\nimport sys\nprint('==ERROR== ERR_NVGPUCTRPERM - no permission')\n"
                   "sys.exit(0 if sys.argv[1:] == ['--version'] else 1)\n")  # fmt: skip
    ncu.chmod(0o755)
    monkeypatch.setattr(roofline, "find_ncu", lambda: str(ncu))
    out = tmp_path / "roofline-ncu"
    assert roofline.main(["--campaign", "--out", str(out), "--case", "cylinder"]) == 1
    report = (out / "roofline.md").read_text()
    assert "no table: ncu exited with status 1" in report and "ERR_NVGPUCTRPERM" in report
    assert "no table for cylinder" in capsys.readouterr().err


def test_run_tiles_case_profiles_the_tiled_neighbour_passes():
    """--run tg3d-256-tiles is tg3d-256's step with numerics.neighbour_tiles: its profiled step launches the four tiled
    neighbour passes (RK2: one each) in place of the general ones (a try on the CPU at 12^3)."""
    launched = roofline.run("tg3d-256-tiles", "cpu", warmup=1, steps=1, cells=12)
    for name in ("eval_divergence_tiled", "eval_momentum_rhs_tiled", "eval_divergence_on_nodes_tiled",
                 "eval_momentum_rhs_on_nodes_tiled"):  # fmt: skip
        assert launched[name] == 1, launched
    assert "eval_divergence" not in launched and "eval_momentum_rhs_on_nodes" not in launched
