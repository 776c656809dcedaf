"""The GPU campaign (benchmarks/campaign.py, benchmarks/campaign.toml): the case file parses, every case runs an
existing script on an existing scene with overrides the scene accepts, --list works, and a recorded case is
skipped (trivial CPU commands; seconds)."""

import importlib.util
import json
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from warp_rsph.scene import builtin_scenes, load_scene, parse_override

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))
import campaign  # noqa: E402

DEFAULT_SCENE = {"examples/flow_past_body.py": "cylinder", "examples/swimmer.py": "swimmer-2d",
                 "examples/falling_sphere.py": "falling-sphere", "examples/poiseuille.py": "poiseuille",
                 "benchmarks/ib_cost.py": "sphere"}  # fmt: skip


def _option(argv: list[str], name: str) -> list[str]:
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == name]


def test_every_case_names_an_existing_script_scene_and_overrides():
    cases = campaign.load_cases()
    assert len(cases) >= 60
    outputs = [c.output for c in cases.values()]
    assert len(set(outputs)) == len(outputs), "two cases write the same output"
    for case in cases.values():
        for command in filter(None, (case.command, case.resume)):
            argv = shlex.split(command)
            assert argv[0] in ("python", "warp-rsph"), case.name
            if argv[0] == "python" and argv[1] == "-m":
                assert importlib.util.find_spec(argv[2]) is not None, case.name
                continue
            script = argv[1] if argv[0] == "python" else None
            if script is not None:
                assert (ROOT / script).is_file(), f"{case.name}: no {script}"
            scene = None
            if argv[0] == "warp-rsph" and argv[1] == "run":
                scene = argv[2]
            elif "--restart" not in argv:
                scene = (_option(argv, "--scene") or [DEFAULT_SCENE.get(script)])[0]
            if scene is None:
                continue
            assert scene in builtin_scenes(), f"{case.name}: no scene {scene}"
            overrides = dict(parse_override(s) for s in _option(argv, "--set"))
            load_scene(scene).replace(**overrides)  # raises on a key the scene does not have


def test_list_prints_every_case(capsys):
    assert campaign.main(["--list"]) == 0
    out = capsys.readouterr().out
    for name in campaign.load_cases():
        assert f"| {name} |" in out
    assert campaign.main(["--list", "no-such-case"]) == 2


def _write_cases(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_a_recorded_case_is_skipped_and_the_budget_holds(tmp_path):
    cases = _write_cases(tmp_path / "cases.toml", """
[cases.writes]
what = "writes its output"
command = "python -c \\"import pathlib; p = pathlib.Path('{out}') / 'count'; n = int(p.read_text()) + 1 if p.exists() else 1; p.write_text(str(n)); open('{output}', 'w').write('x')\\""
gpu_s = 1
output = "writes.txt"

[cases.prints]
what = "prints its result"
command = "python -c \\"print('the result')\\""
gpu_s = 1
output = "prints.log"

[cases.too-long]
what = "does not fit a 50 s budget"
command = "python -c \\"open('{output}', 'w').write('x')\\""
gpu_s = 100
output = "too-long.txt"
""")  # noqa: E501
    out = tmp_path / "out"
    args = ["--cases", str(cases), "--out", str(out), "--budget-s", "50"]
    assert campaign.main([*args, "*"]) == 1  # too-long did not fit
    assert (out / "writes.txt").read_text() == "x" and (out / "count").read_text() == "1"
    assert "the result" in (out / "prints.log").read_text()
    assert not (out / "too-long.txt").exists()
    assert campaign.main([*args, "writes", "prints"]) == 0
    assert (out / "count").read_text() == "1", "a recorded case ran again"
    log = [json.loads(line) for line in (out / "campaign.jsonl").read_text().splitlines()]
    assert [r["case"] for r in log] == ["writes", "prints"] and all(r["recorded"] for r in log)
    assert campaign.main(["--cases", str(cases), "--out", str(out), "too-long"]) == 0  # no budget: it runs


def test_a_case_in_legs_is_recorded_when_its_run_reaches_t_end(tmp_path):
    leg = ("python -c \\\"import json, pathlib; c = pathlib.Path('{checkpoint}'); t = float(c.read_text()) + 1 "
           "if c.exists() else 1.0; c.write_text(str(t)); open('{output}', 'a').write(json.dumps("
           "{{'t_end': t, 't_requested': 2.0}}) + chr(10))\\\"")
    cases = _write_cases(tmp_path / "cases.toml", f"""
[cases.legs]
what = "two legs"
command = "{leg}"
resume = "{leg}"
gpu_s = 1
legs = 2
output = "legs.jsonl"
""")
    out = tmp_path / "out"
    args = ["--cases", str(cases), "--out", str(out), "legs"]
    assert campaign.main(args) == 1 and not (out / "legs.jsonl").exists()  # t = 1 of 2
    assert campaign.main(args) == 0
    lines = [json.loads(s) for s in (out / "legs.jsonl").read_text().splitlines()]
    assert [r["t_end"] for r in lines] == [1.0, 2.0]
    assert not (out / ".partial" / "legs.h5").exists()


def test_a_bad_case_file_is_refused(tmp_path):
    bad = _write_cases(tmp_path / "bad.toml", '[cases.x]\nwhat = "no command"\ngpu_s = 1\noutput = "x.log"\n')
    with pytest.raises(campaign.CampaignError, match="missing command"):
        campaign.load_cases(bad)
    plan = _write_cases(tmp_path / "plan.toml", '[plan]\norder = ["x"]\n')
    with pytest.raises(campaign.CampaignError, match="only \\[cases.NAME\\]"):
        campaign.load_cases(plan)


def test_an_output_folder_is_recorded_only_after_an_accepted_exit(tmp_path):
    make = "python -c \\\"import os, sys; os.makedirs('{output}'); sys.exit(3)\\\""
    cases = _write_cases(tmp_path / "cases.toml", f"""
[cases.blowup]
what = "a run the guard stops (exit 3): its folder is the result"
command = "{make}"
gpu_s = 1
output = "blowup"
exit_ok = [0, 3]

[cases.crash]
what = "a run that fails (exit 3 not accepted)"
command = "{make}"
gpu_s = 1
output = "crash"
""")
    out = tmp_path / "out"
    assert campaign.main(["--cases", str(cases), "--out", str(out), "*"]) == 1
    assert (out / "blowup").is_dir() and not (out / "crash").exists()


def test_jobs_run_cases_at_once_and_each_is_recorded(tmp_path):
    # each case writes its own mark, then waits for the other's: only cases run at once both finish in time
    wait = ("python -c \\\"import pathlib, sys, time; d = pathlib.Path('{out}'); (d / '{me}').touch(); "
            "t = time.time(); [time.sleep(0.05) for _ in iter(lambda: not (d / '{other}').exists() "
            "and time.time() - t < 30, False)]; sys.exit(0 if (d / '{other}').exists() else 1) "
            "if open('{output}', 'w').write('x') else 1\\\"")
    cases = _write_cases(tmp_path / "cases.toml", "".join(f"""
[cases.{me}]
what = "waits for {other}"
command = "{wait.replace('{me}', me).replace('{other}', other)}"
gpu_s = 1
output = "{me}.txt"
""" for me, other in (("a", "b"), ("b", "a"))))
    out = tmp_path / "out"
    assert campaign.main(["--cases", str(cases), "--out", str(out), "--jobs", "2", "a", "b"]) == 0
    log = [json.loads(line) for line in (out / "campaign.jsonl").read_text().splitlines()]
    assert sorted(r["case"] for r in log) == ["a", "b"]
    assert all(r["recorded"] and r["rc"] == 0 and r["jobs"] == 2 for r in log)
    assert campaign.main(["--cases", str(cases), "--out", str(tmp_path / "one"), "--jobs", "0", "a"]) == 2


FAKE_LEG = '''
import json, pathlib, signal, sys, time

output, checkpoint, mode = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]), sys.argv[3]
t = float(checkpoint.read_text()) if checkpoint.exists() else 0.0  # a leg continues from the checkpoint
T_REQUESTED = 2000.0


def summary():
    with open(output, "a") as f:
        f.write(json.dumps({"t_end": t, "t_requested": T_REQUESTED}) + "\\n")


def stop(signum, frame):
    (output.parent / f"{sys.argv[4]}.sigterm").write_text(str(t))  # only SIGTERM can be caught: it came first
    checkpoint.write_text(str(t))
    summary()
    if mode == "trap":
        sys.exit(143)  # as the examples run in legs do


signal.signal(signal.SIGTERM, stop)
(output.parent / f"{sys.argv[4]}.started").touch()
while t < T_REQUESTED:  # a step every 10 ms on the first call, at once when resumed
    time.sleep(0.01 if sys.argv[4].endswith("first") else 0.0)
    t += 1.0
checkpoint.write_text(str(t))
summary()
'''


def test_the_budget_stops_a_case_with_sigterm_then_sigkill_and_a_legged_case_resumes(tmp_path, monkeypatch):
    """When the budget is spent a running case gets SIGTERM, and SIGKILL only if it is still running GRACE_S later;
    a case in legs stopped so keeps its checkpoint and summary in .partial and the next call resumes it from them."""
    (tmp_path / "fake_leg.py").write_text(FAKE_LEG)
    fake = f"python {tmp_path / 'fake_leg.py'} {{output}} {{checkpoint}}"
    cases = _write_cases(tmp_path / "cases.toml", "".join(f"""
[cases.{name}]
what = "a leg that {what}"
command = "{fake} {mode} {name}-first"
resume = "{fake} {mode} {name}-resumed"
gpu_s = 1
legs = 2
output = "{name}.jsonl"
""" for name, mode, what in (("legs", "trap", "stops at SIGTERM"), ("stubborn", "stay", "runs on after SIGTERM"))))
    monkeypatch.setattr(campaign, "GRACE_S", 2.0)
    out = tmp_path / "out"
    args = ["--cases", str(cases), "--out", str(out), "--jobs", "2", "legs", "stubborn"]
    assert campaign.main([*args, "--budget-s", "3"]) == 1
    log = {r["case"]: r for r in map(json.loads, (out / "campaign.jsonl").read_text().splitlines())}
    assert log["legs"]["stop_signal"] == "SIGTERM" and log["legs"]["rc"] == 143
    assert log["stubborn"]["stop_signal"] == "SIGKILL" and log["stubborn"]["rc"] == -9
    assert not any(r["recorded"] for r in log.values()) and all(r["stopped_by_budget"] for r in log.values())
    for name in ("legs", "stubborn"):
        reached = float((out / ".partial" / f"{name}-first.sigterm").read_text())
        assert 0.0 < reached < 2000.0  # it had stepped, and was stopped before its end
        assert float((out / ".partial" / f"{name}.h5").read_text()) == reached  # the checkpoint is kept
        assert json.loads((out / ".partial" / f"{name}.jsonl").read_text())["t_end"] == reached
    said = []
    outcome = campaign.run(campaign.select(campaign.load_cases(cases), ["legs"]), out, "cpu", 1.0, say=said.append)
    assert outcome == {"legs": "skipped: does not fit"} and "less than the 2 s grace" in said[0]  # 1 s: not started
    assert campaign.main(args) == 0  # no budget: both resume from their checkpoints and reach their end
    log = [json.loads(line) for line in (out / "campaign.jsonl").read_text().splitlines()]
    assert all("-resumed" in r["command"] and r["recorded"] for r in log[2:]) and len(log) == 4
    for name in ("legs", "stubborn"):
        summaries = [json.loads(line) for line in (out / f"{name}.jsonl").read_text().splitlines()]
        assert summaries[-1]["t_end"] == 2000.0 and summaries[0]["t_end"] < 2000.0
        assert not (out / ".partial" / f"{name}.h5").exists()



def test_sigterm_to_the_campaign_stops_its_running_case_the_same_way(tmp_path):
    """SIGTERM to the campaign itself (an outer time limit) is passed on to its running case as at the budget's
    end: the leg keeps its checkpoint, the call records the stop and exits 143."""
    (tmp_path / "fake_leg.py").write_text(FAKE_LEG)
    fake = f"python {tmp_path / 'fake_leg.py'} {{output}} {{checkpoint}} trap"
    cases = _write_cases(tmp_path / "cases.toml", f"""
[cases.legs]
what = "a leg that stops at SIGTERM"
command = "{fake} legs-first"
resume = "{fake} legs-resumed"
gpu_s = 1
output = "legs.jsonl"
""")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, str(ROOT / "benchmarks" / "campaign.py"), "--cases", str(cases),
                             "--out", str(out), "--device", "cpu", "legs"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        started = time.monotonic()
        while not (out / ".partial" / "legs-first.started").exists() and time.monotonic() - started < 120:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, stderr
    assert "campaign: SIGTERM: stopping the running cases" in stderr
    (record,) = map(json.loads, (out / "campaign.jsonl").read_text().splitlines())
    assert record["stop_signal"] == "SIGTERM" and record["stopped_by_signal"] and not record["stopped_by_budget"]
    assert record["rc"] == 143 and not record["recorded"]
    reached = float((out / ".partial" / "legs-first.sigterm").read_text())
    assert float((out / ".partial" / "legs.h5").read_text()) == reached < 2000.0  # the next call resumes from it


SPAN = '''
import pathlib, sys, time

out, name, seconds = pathlib.Path(sys.argv[1]), sys.argv[2], float(sys.argv[3])
t0 = time.time()
time.sleep(seconds)
(out / f"{name}.span").write_text(f"{t0} {time.time()}")
print(name, "slept", seconds)  # a printing case's output is its stdout
'''


def test_a_case_that_takes_every_slot_runs_alone_and_cases_start_in_order(tmp_path):
    """slots = 2 of --jobs 2: the large case runs with no other beside it; the small ones run two at once before
    and after it, in the file's order (the large one is not passed over by the small one behind it)."""
    (tmp_path / "span.py").write_text(SPAN)
    cases = _write_cases(tmp_path / "cases.toml", "".join(f"""
[cases.{name}]
what = "sleeps {seconds} s"
command = "python {tmp_path / 'span.py'} {{out}} {name} {seconds}"
gpu_s = 1
output = "{name}.log"
{extra}
""" for name, seconds, extra in (("small1", 0.6, ""), ("small2", 0.6, ""), ("large", 0.6, "slots = 2"),
                                 ("small3", 0.3, ""), ("small4", 0.3, ""))))
    out = tmp_path / "out"
    assert campaign.main(["--cases", str(cases), "--out", str(out), "--jobs", "2", "*"]) == 0
    span = {p.stem: tuple(map(float, p.read_text().split())) for p in out.glob("*.span")}
    assert len(span) == 5

    def overlap(a, b):
        return span[a][0] < span[b][1] and span[b][0] < span[a][1]

    assert overlap("small1", "small2") and overlap("small3", "small4")  # two slots: two small cases at once
    assert not any(overlap("large", s) for s in ("small1", "small2", "small3", "small4"))
    assert span["large"][0] >= max(span["small1"][1], span["small2"][1]) - 0.05
    assert min(span["small3"][0], span["small4"][0]) >= span["large"][1] - 0.05
    bad = _write_cases(tmp_path / "bad.toml", '[cases.x]\nwhat = "x"\ncommand = "python -c 1"\ngpu_s = 1\n'
                                              'output = "x.log"\nslots = 0\n')
    with pytest.raises(campaign.CampaignError, match="slots"):
        campaign.load_cases(bad)


def test_a_case_in_legs_starts_whatever_its_estimate_and_keeps_what_it_reaches(tmp_path, monkeypatch):
    """With a budget far below a case's estimate, a case in legs still starts (its stopped leg keeps a checkpoint to
    resume from), where a case of one run with the same estimate is not started (a stopped run of it is lost)."""
    (tmp_path / "fake_leg.py").write_text(FAKE_LEG)
    fake = f"python {tmp_path / 'fake_leg.py'} {{output}} {{checkpoint}}"
    cases = _write_cases(tmp_path / "cases.toml", f"""
[cases.long-legs]
what = "a long case in legs"
command = "{fake} trap long-legs-first"
resume = "{fake} trap long-legs-resumed"
gpu_s = 1000
legs = 3
output = "long-legs.jsonl"

[cases.long-run]
what = "a long case of one run"
command = "python -c \\"open('{{output}}', 'w').write('x')\\""
gpu_s = 1000
output = "long-run.txt"
""")
    monkeypatch.setattr(campaign, "GRACE_S", 2.0)
    out = tmp_path / "out"
    said = []
    outcome = campaign.run(campaign.select(campaign.load_cases(cases), ["long-*"]), out, "cpu", 5.0,
                           say=lambda text, **_: said.append(text))  # fmt: skip
    assert outcome == {"long-legs": "not recorded", "long-run": "skipped: does not fit"}
    assert any("long-run: estimated 1000 s" in line and "not started" in line for line in said)
    reached = float((out / ".partial" / "long-legs.h5").read_text())
    assert 0.0 < reached < 2000.0  # it stepped, was stopped by the budget and kept its checkpoint
    assert not (out / "long-run.txt").exists()
