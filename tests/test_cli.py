"""Front-door command lines: the demo's learning stage and emp-learn."""

import json

import numpy as np

from emp_core.tasks.taskfile import load_task_file
from emp_ros import demo as demo_cli
from emp_ros import learn as learn_cli


def test_demo_learning_stage_writes_policy_and_figures(tmp_path, monkeypatch):
    monkeypatch.setenv("EMP_DATASETS", str(tmp_path / "absent"))  # built-in demonstration
    code = demo_cli.main(["--out", str(tmp_path / "out"), "--no-closed-loop"])
    assert code == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["source"].startswith("built-in")
    assert summary["certificate"]["ok"] and summary["nominal_rollout"]["status"] == "converged"
    for name in (
        "policy_3d.png",
        "lyapunov_levels.png",
        "orientation_errors.png",
        "policy.npz",
        "task.npz",
    ):
        assert (tmp_path / "out" / name).stat().st_size > 1000, name


def test_emp_learn_builtin_and_errors(tmp_path, capsys):
    out = tmp_path / "task.npz"
    assert learn_cli.main(["builtin:book_placing", "-o", str(out), "--end-object", "rack"]) == 0
    bundle = load_task_file(out)
    seg = bundle.segments[0]
    assert bundle.object_names == ("rack",)
    # the keypose is the policy's attractor expressed in the rack's nominal frame
    nominal = np.asarray(seg.task.nominal_object_poses["rack"])
    assert np.allclose(
        nominal[:3] + seg.task.end.keypose[:3], seg.policy.attractor_pose[:3], atol=1e-9
    )
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((3, 5)))
    assert learn_cli.main([str(bad), "-o", str(tmp_path / "x.npz")]) == 1
    assert "emp-learn: error:" in capsys.readouterr().err


def test_emp_learn_records_symmetries(tmp_path, capsys):
    out = tmp_path / "task.npz"
    args = ["builtin:book_placing", "-o", str(out), "--end-object", "rack"]
    assert learn_cli.main([*args, "--symmetry", "rack:z2"]) == 0
    assert load_task_file(out).symmetries == {"rack": "z2"}
    assert learn_cli.main([*args, "--symmetry", "shelf:z2"]) == 1
    assert "symmetries name ['shelf']" in capsys.readouterr().err
