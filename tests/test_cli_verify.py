"""certify verify: tubes around a trajectory set, verify.json and the picture; LSTM certificates refused."""

import json
from pathlib import Path

import pytest

from certify.certificates import train_certificate
from certify.cli import main


@pytest.fixture(scope="module")
def files(tmp_path_factory, parking, follower_set):
    from certify.certificates import train_certificate

    d = tmp_path_factory.mktemp("verify")
    train = follower_set.select(follower_set.task_index < 5)
    cert, _ = train_certificate(train, parking.family(), model="mlp", param="structured", seed=0)
    cert.env = "parking"
    cert.save(d / "cert.pt")
    lstm, _ = train_certificate(train, parking.family(), model="lstm", param="structured", seed=0,
                                max_steps=1, min_steps=0)
    lstm.env = "parking"
    lstm.save(d / "lstm.pt")
    follower_set.select([0]).save(d / "one.npz")  # one trajectory of task 0
    return d


def test_verify_tubes_writes_verdicts(files, capsys):
    out = files / "out"
    rc = main(["verify", "--certificate", str(files / "cert.pt"), "--trajectories", str(files / "one.npz"),
               "--region", "tube:0.01", "--timeout", "5", "-o", str(out)])
    assert rc == 0
    doc = json.loads((out / "verify.json").read_text())
    n = doc["summary"]["regions"]
    assert n > 10 and sum(doc["summary"]["counts"].values()) == n
    assert doc["summary"]["counts"]["verified"] >= n // 2
    r = doc["regions"][0]
    assert r["task"] == 0 and r["condition"] == 2 and isinstance(r["action"], list) and len(r["low"]) == 4
    assert doc["meta"]["certificate_kind"] == "structured-mlp" and doc["meta"]["eps"]["0"] > 0
    assert (out / "regions.png").stat().st_size > 1000
    assert "region verification" in capsys.readouterr().out


def test_lstm_certificates_are_refused_with_the_reason(files, capsys):
    rc = main(["verify", "--certificate", str(files / "lstm.pt"), "--trajectories", str(files / "one.npz"),
               "--region", "tube:0.01", "-o", str(files / "no")])
    assert rc == 2
    assert "MLP certificates" in capsys.readouterr().err


def test_bad_region_and_conditions_exit_2(files, capsys):
    base = ["verify", "--certificate", str(files / "cert.pt"), "-o", str(files / "bad")]
    assert main(base + ["--region", "start"]) == 2  # start sets need an agent
    assert "agent" in capsys.readouterr().err
    assert main(base + ["--region", "tube:0.1", "--trajectories", str(files / "one.npz"), "--conditions", "4"]) == 2
    assert "conditions 1, 2, 3 and unsafe" in capsys.readouterr().err
    assert main(base + ["--region", "tube:0.1", "--trajectories", str(files / "one.npz"), "--conditions",
                        "2,unsafes"]) == 2
    err = capsys.readouterr().err
    assert "--conditions" in err and len(err.strip().splitlines()) == 1


def test_verify_reach_avoid_and_unsafe_next_to_a_parked_car(files, tmp_path, parking, follower_set):
    """A box beside the rear parked car whose step (full right steer) collides: condition 2 is falsified in the
    default reach-avoid view with a re-checked witness, and verified by --plain (the blind spot it closes);
    "unsafe" verifies C = x_i on a box inside the parked car."""
    import numpy as np

    from certify.trajectories import TrajectorySet

    s0 = np.array([[-10.0, 2.0, -0.05, 4.9], [-10.0, 0.0, 0.0, 0.0], [-10.0, 0.0, 0.0, 0.0]])  # then in the car
    ts = TrajectorySet(states=s0, actions=np.array([[0.0, -1.0], [0.0, 0.0]]), lengths=[3], task_index=[5],
                       solved=[False], goal_mask=np.zeros(3, bool), meta=dict(follower_set.meta))
    ts.save(tmp_path / "near.npz")
    out = tmp_path / "ra"
    args = ["verify", "--certificate", str(files / "cert.pt"), "--trajectories", str(tmp_path / "near.npz"),
            "--region", "tube:0.02", "--timeout", "10", "-q"]
    assert main(args + ["--conditions", "2,unsafe", "-o", str(out)]) == 0
    doc = json.loads((out / "verify.json").read_text())
    assert doc["meta"]["reach_avoid"] is True and doc["meta"]["conditions"] == [2, "unsafe"]
    c2 = [r for r in doc["regions"] if r["condition"] == 2]
    assert [r["status"] for r in c2] == ["falsified", "verified"]  # the box inside the car: not condition 2's
    assert c2[0]["reach_avoid"] is True
    w = np.array(c2[0]["witness"])
    assert np.all(np.abs(w - s0[0]) <= 0.02 + 1e-12)
    assert not parking.violates(w) and c2[0]["witness_next_unsafe"] is True
    nxt = parking.step(w[None], np.array([c2[0]["witness_action"]]))
    assert parking.violates(nxt)[0] and c2[0]["next_cert_value"] == pytest.approx(1 / 6) and c2[0]["margin"] < 0
    unsafe = [r for r in doc["regions"] if r["condition"] == "unsafe"]
    assert [r["status"] for r in unsafe] == ["verified", "verified"]  # vacuous, then C = x_i in the car
    assert doc["summary"]["by_condition"]["2"]["falsified"] == 1
    assert main(args + ["--plain", "-o", str(tmp_path / "plain")]) == 0
    plain = json.loads((tmp_path / "plain" / "verify.json").read_text())
    assert plain["regions"][0]["status"] == "verified" and plain["meta"]["reach_avoid"] is False


def test_condition_3_holds_by_construction_for_the_structured_certificate(files):
    out = files / "c3"
    assert main(["verify", "--certificate", str(files / "cert.pt"), "--region", "start", "--conditions", "3",
                 "--tasks", "0-2,7", "-o", str(out)]) == 0
    doc = json.loads((out / "verify.json").read_text())
    assert [r["condition"] for r in doc["regions"]] == [3, 3, 3, 3]
    assert all(r["status"] == "verified" and len(r["low"]) == 8 for r in doc["regions"])


def test_convex_train_check_and_verify(tmp_path, parking, follower_set, capsys):
    """certify train --model convex writes JSON that certify check and certify verify read."""
    import numpy as np

    from certify.trajectories import Trajectory, TrajectorySet

    runs = tmp_path / "runs.npz"
    follower_set.select(follower_set.task_index < 6).save(runs)
    assert main(["train", "--trajectories", str(runs), "--model", "convex", "--param", "paper",
                 "-o", str(tmp_path / "convex.json")]) == 0
    assert main(["check", "--trajectories", str(runs), "--certificate", str(tmp_path / "convex.json"),
                 "-o", str(tmp_path / "chk")]) == 0
    report = json.loads((tmp_path / "chk" / "report.json").read_text())
    assert report["summary"]["transitions"] > 0
    # region verification of the quadratic convex certificate (McCormick planes for its products)
    one = tmp_path / "one.npz"
    follower_set.select([0]).save(one)
    assert main(["verify", "--certificate", str(tmp_path / "convex.json"), "--trajectories", str(one),
                 "--region", "tube:0.01", "--timeout", "5", "-o", str(tmp_path / "v")]) == 0
    doc = json.loads((tmp_path / "v" / "verify.json").read_text())
    assert doc["meta"]["certificate_kind"] == "convex-offsets-quadratic" and doc["summary"]["regions"] > 10
    # a looped trajectory: no certificate, the conflicts are written and the exit status is 1
    tr = follower_set[0]
    states = np.concatenate([tr.states[:10], tr.states[8:10], tr.states[10:]])
    actions = np.concatenate([tr.actions[:10], tr.actions[8:10], tr.actions[10:]])
    looped = TrajectorySet.from_trajectories([Trajectory(states, actions, 0, True,
                                                         parking.family().task(0).goal.contains(states))],
                                             meta=follower_set.meta)
    looped.save(tmp_path / "looped.npz")
    assert main(["train", "--trajectories", str(tmp_path / "looped.npz"), "--model", "convex",
                 "-o", str(tmp_path / "no.json")]) == 1
    conflicts = json.loads((tmp_path / "no.json.conflicts.json").read_text())
    assert not conflicts["feasible"] and all(8 <= c["step"] <= 11 for c in conflicts["conflicts"])
    assert not (tmp_path / "no.json").exists()


def test_verify_with_another_envs_certificate_names_the_mismatch(files, capsys):
    """A Car-Parking certificate verified on --env reacher was a TypeError about Reacher parameters."""
    rc = main(["verify", "--certificate", str(files / "cert.pt"), "--trajectories", str(files / "one.npz"),
               "--region", "tube:0.01", "--env", "reacher", "-o", str(files / "bad")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "--env reacher: the certificate" in err and "'parking'" in err, err
    assert len(err.splitlines()) == 1 and not (files / "bad").exists()


def test_verify_with_another_envs_trajectories_names_the_env(files, tmp_path, capsys):
    """It gave a misleading region-dimension message where check names the env mismatch."""
    import certify
    from certify.policies import RandomPolicy
    from certify.simulator_rollout import rollout_any

    reacher = certify.make_model("reacher")
    path = tmp_path / "reacher.npz"
    rollout_any(reacher, RandomPolicy(reacher.action_dim, 0), [0], seed=0).save(path)
    rc = main(["verify", "--certificate", str(files / "cert.pt"), "--trajectories", str(path), "--region",
               "tube:0.01", "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "are of environment 'reacher', the certificate of 'parking'" in err, err


@pytest.mark.parametrize("radius", ["-1", "nan", "inf", "abc"])
def test_tube_radius_must_be_a_finite_non_negative_number(files, capsys, radius):
    rc = main(["verify", "--certificate", str(files / "cert.pt"), "--trajectories", str(files / "one.npz"),
               "--region", f"tube:{radius}", "-o", str(files / "bad")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and f"--region tube:{radius}: the tube radius" in err and len(err.splitlines()) == 1, err


def test_verify_has_quiet(files, capsys):
    out = files / "quiet"
    rc = main(["verify", "--certificate", str(files / "cert.pt"), "--trajectories", str(files / "one.npz"),
               "--region", "tube:0.01", "--timeout", "2", "--tasks", "0", "-q", "-o", str(out)])
    captured = capsys.readouterr()
    assert rc == 0 and "verifying" not in captured.out and captured.err == ""


ROOT = Path(__file__).resolve().parents[1]


def test_verify_conditions_2_and_3_together_writes_the_picture(tmp_path, parking, follower_set, capsys):
    """--conditions 2,3: tube records (d numbers) and boundary records (2 d numbers) in one regions.png."""
    train = follower_set.select(follower_set.task_index < 5)
    cert, _ = train_certificate(train, parking.family(), model="mlp", seed=0)
    cert.env = "parking"
    cert.save(tmp_path / "cert.pt")
    follower_set.select([0]).save(tmp_path / "one.npz")
    out = tmp_path / "out"
    rc = main(["verify", "--certificate", str(tmp_path / "cert.pt"), "--trajectories", str(tmp_path / "one.npz"),
               "--region", "tube:0.01", "--conditions", "2,3", "--timeout", "1", "--max-boxes", "50",
               "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    doc = json.loads((out / "verify.json").read_text())
    assert {r["condition"] for r in doc["regions"]} == {2, 3}
    assert (out / "regions.png").stat().st_size > 1000


def test_regions_picture_is_written_atomically(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from verifiers.region_runs import RegionRecord, plot_regions

    def half_write(self, fname, *a, **k):
        Path(fname).write_bytes(b"\x89PNG half")
        raise OSError("disk full")

    monkeypatch.setattr(Figure, "savefig", half_write)
    rec = RegionRecord(0, "r", [0.0, 0.0], [1.0, 1.0], "none", 2, "verified", 0.1, 1, 0.0, 0)
    with pytest.raises(OSError):
        plot_regions([rec], tmp_path / "regions.png")
    assert list(tmp_path.iterdir()) == []


def test_verify_box_of_the_wrong_dimension_is_one_line_exit_2(tmp_path, cert_path, capsys):
    rc = main(["verify", "--certificate", str(cert_path), "--region", "box:1,2/3,4", "--agent",
               str(ROOT / "certify" / "agents" / "shipped" / "ppo_clip_x.zip"), "--tasks", "5",
               "-o", str(tmp_path / "v")])
    err = capsys.readouterr().err
    assert rc == 2 and "4 numbers" in err and len(err.strip().splitlines()) == 1, err
