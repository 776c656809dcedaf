"""``outputs.remove_stale_temporaries``: what a run killed in the middle of a write leaves (its own ``*.tmp``
files and the temporaries USD writes through while saving them) is removed; the user's files stay."""

from warp_rsph.outputs import remove_outputs, remove_stale_temporaries

OURS = ["diagnostics.h5.tmp", "fields.h5.tmp", "stage.tmp.usda", "stage.tmp.QcaCKq", "checkpoints/step_000100.h5.tmp",
        "checkpoints/latest.tmp", "stage_clips/stage.000100.tmp.usdc", "stage_clips/stage.000100.tmp.Ab_9zX"]
THEIRS = ["notes.tmp", "my.tmp.usda", "stage.tmp", "diagnostics.h5", "checkpoints/step_000100.h5",
          "checkpoints/mine.tmp", "stage_clips/stage.000100.usdc", "stage_clips/other.tmp.usdc", "plots/notes.tmp"]


def test_stale_temporaries_of_the_run_are_removed_and_the_users_files_stay(tmp_path):
    for name in OURS + THEIRS:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("x")
    removed = remove_stale_temporaries(tmp_path)
    assert sorted(str(p.relative_to(tmp_path)) for p in removed) == sorted(OURS)
    left = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    assert left == sorted(THEIRS)


def test_overwrite_removes_a_left_usd_temporary_of_the_stage(tmp_path):
    for name in ("stage.usda", "stage.tmp.QcaCKq", "notes.txt"):
        (tmp_path / name).write_text("x")
    assert sorted(p.name for p in remove_outputs(tmp_path)) == ["stage.tmp.QcaCKq", "stage.usda"]
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]
