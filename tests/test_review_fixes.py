"""Regression tests for bugs found in review (each failed before its fix)."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from certify.certificates import train_certificate
from certify.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_compare_keeps_agents_whose_names_collide_apart(tmp_path, cert_path):
    """Two zips with the same file name: both agents appear in the scores (figure, summary, report)."""
    for d, zip_name in (("a", "ppo_clip_x.zip"), ("b", "ppo_time.zip")):
        (tmp_path / d).mkdir()
        shutil.copy(ROOT / "examples" / "agents" / zip_name, tmp_path / d / "ppo.zip")
    out = tmp_path / "cmp"
    code = main(["compare", "--agent", str(tmp_path / "a" / "ppo.zip"), "--agent", str(tmp_path / "b" / "ppo.zip"),
                 "--certificate", str(cert_path), "--tasks", "4-5", "--episodes", "1", "-o", str(out), "-q"])
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    names = [a["name"] for a in report["agents"]]
    assert len(set(names)) == 2, names
    for a in report["agents"]:  # each row's numbers are those of the report it points to
        sub = json.loads((out / a["report"]).read_text())
        assert a["violation_pct"] == sub["summary"]["test"]["violation_pct"]
    rows = [line for line in (out / "summary.md").read_text().splitlines() if line.startswith("| ppo")]
    assert len(set(r.split("|")[1] for r in rows)) == 2, rows


def test_stochastic_agent_rollout_does_not_depend_on_progress_display(parking):
    """The CLI passes a progress callback only on a terminal: the trajectories must not change with it."""
    from certify.agents import load_agent

    spec = str(ROOT / "examples" / "agents" / "ppo_time.zip")
    plain = load_agent(spec, parking, deterministic=False).rollout(parking, [5, 6, 7], episodes=2, seed=0)
    calls = []
    shown = load_agent(spec, parking, deterministic=False).rollout(parking, [5, 6, 7], episodes=2, seed=0,
                                                                    progress=calls.append)
    assert calls and calls[-1] == 6 and calls == sorted(calls)
    assert np.array_equal(plain.lengths, shown.lengths)
    assert np.array_equal(plain.states, shown.states) and np.array_equal(plain.actions, shown.actions)


def test_scripted_random_agent_follows_the_rollout_seed(parking):
    """--agent scripted:random --seed S: the actions depend on S, and the same seed gives the same rollout."""
    from certify.agents import load_agent
    from certify.policies import RandomPolicy
    from certify.rollout import rollout

    agent = load_agent("scripted:random", parking)
    a = agent.rollout(parking, [0, 1], episodes=2, seed=0)
    b = agent.rollout(parking, [0, 1], episodes=2, seed=1)
    again = agent.rollout(parking, [0, 1], episodes=2, seed=0)
    assert not np.array_equal(a.actions[:5], b.actions[:5])
    assert np.array_equal(a.lengths, again.lengths) and np.array_equal(a.actions, again.actions)
    # and it is what `certify rollout --policy random --seed 1` rolls out
    ref = rollout(parking, RandomPolicy(parking.action_dim, 1), [0, 1], episodes=2, seed=1)
    assert np.array_equal(b.states, ref.states)


@pytest.mark.parametrize("model", ["mlp", "convex"])
def test_train_with_an_env_that_does_not_fit_the_states_is_one_line_exit_2(tmp_path, follower_set, capsys, model):
    path = tmp_path / "parking.npz"
    follower_set.save(path)
    code = main(["train", "--trajectories", str(path), "--env", "reacher", "--model", model,
                 "-o", str(tmp_path / "c.pt")])
    err = capsys.readouterr().err
    assert code == 2 and "dimension 4" in err and len(err.strip().splitlines()) == 1, err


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


def test_convex_certificate_save_is_atomic(tmp_path, monkeypatch):
    """A save that fails half-way leaves the previous file as it was (README: nothing half-written)."""
    import verifiers.convex as convex

    cert = convex.ConvexCertificate(np.ones(3), {0: 0.0}, "affine", lambda s, i: s, lambda i: 0.01, state_dim=2,
                                    env="parking")
    path = cert.save(tmp_path / "convex.json")
    before = path.read_text()

    def bad_dumps(*a, **k):
        return '{"weights": "\ud800"}'  # a lone surrogate: encoding fails once the file is open

    monkeypatch.setattr(convex.json, "dumps", bad_dumps)
    with pytest.raises(UnicodeEncodeError):
        cert.save(path)
    assert path.read_text() == before
    assert [p.name for p in tmp_path.iterdir()] == ["convex.json"]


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


def test_check_agent_honours_absorbing(tmp_path, cert_path):
    """--absorbing with --agent was silently ignored (only --trajectories passed it on); reach-avoid (absorbing
    failures included) is now the default, --absorbing its alias and --plain the way out."""
    base = ["check", "--agent", "scripted:random", "--env", "parking", "--certificate", str(cert_path),
            "--tasks", "0-5", "--episodes", "2", "--quiet"]
    assert main(base + ["--plain", "-o", str(tmp_path / "plain")]) == 0
    assert main(base + ["--absorbing", "-o", str(tmp_path / "abs")]) == 0
    plain = json.loads((tmp_path / "plain" / "report.json").read_text())
    absorbed = json.loads((tmp_path / "abs" / "report.json").read_text())
    assert plain["absorbing_failures"] is False and absorbed["absorbing_failures"] is True
    assert absorbed["summary"]["absorbed"] > 0  # random driving crashes
    # one absorbing violation per crash, and the steps into the crashes turn into violations too
    assert absorbed["summary"]["violations"] >= plain["summary"]["violations"] + absorbed["summary"]["absorbed"]


def test_rollout_policy_on_fetch_goes_through_the_simulator(tmp_path):
    """--policy on a simulator-backed env (Fetch) used the batched numpy rollout: a traceback for the
    goal-conditioned greedy policy (array, not dict, observations) and model-only dynamics for others."""
    pytest.importorskip("gymnasium_robotics")
    from certify.trajectories import TrajectorySet

    assert main(["rollout", "--env", "fetch", "--policy", "greedy", "--tasks", "0", "-q",
                 "-o", str(tmp_path / "p.npz")]) == 0
    assert main(["rollout", "--env", "fetch", "--agent", "scripted:greedy", "--tasks", "0", "-q",
                 "-o", str(tmp_path / "a.npz")]) == 0
    p, a = TrajectorySet.load(tmp_path / "p.npz"), TrajectorySet.load(tmp_path / "a.npz")
    assert p.meta["producer"] == "certify.simulator_rollout"
    assert np.array_equal(p.states, a.states) and np.array_equal(p.solved, a.solved)


def test_check_agent_passes_feed_to_the_lstm(tmp_path, parking, follower_set, capsys):
    """--feed with --agent was silently ignored (only --trajectories passed it on)."""
    train = follower_set.select(follower_set.task_index < 5)
    lstm, _ = train_certificate(train, parking.family(), model="lstm", seed=0, max_steps=20, min_steps=0)
    lstm.save(tmp_path / "lstm.pt")
    base = ["check", "--agent", "scripted:path-follower", "--certificate", str(tmp_path / "lstm.pt"),
            "--tasks", "0-2", "--quiet"]
    assert main(base + ["--feed", "bogus", "-o", str(tmp_path / "bad")]) == 2
    assert "unknown LSTM feed" in capsys.readouterr().err
    assert main(base + ["--feed", "concatenated", "-o", str(tmp_path / "cat")]) == 0
    assert main(base + ["-o", str(tmp_path / "single")]) == 0
    cat = json.loads((tmp_path / "cat" / "report.json").read_text())["tasks"]
    single = json.loads((tmp_path / "single" / "report.json").read_text())["tasks"]
    assert [t["min_margin"] for t in cat][1:] != [t["min_margin"] for t in single][1:]


def test_figure_2_legend_names_a_certificate_the_first_agent_lacks(tmp_path, monkeypatch):
    """compare --rl-certificates with a first agent that has no RL-trained certificate (e.g. random)."""
    from matplotlib.axes import Axes

    from certify.summary import AgentScore, figure_violations

    labels = []
    bar = Axes.bar

    def spy(self, *a, label=None, **k):
        labels.append(label)
        return bar(self, *a, label=label, **k)

    monkeypatch.setattr(Axes, "bar", spy)
    scores = [AgentScore("random", "cert", 0, 2, 50.0, 0, 2, False),
              AgentScore("follower", "cert", 2, 2, 0.0, 2, 2), AgentScore("follower", "RL-trained", 2, 2, 0.0, 2, 2)]
    figure_violations(scores, tmp_path / "violations", 10.0)
    assert sorted(x for x in labels if x) == ["RL-trained", "cert"]


def test_verify_box_of_the_wrong_dimension_is_one_line_exit_2(tmp_path, cert_path, capsys):
    rc = main(["verify", "--certificate", str(cert_path), "--region", "box:1,2/3,4", "--agent",
               str(ROOT / "examples" / "agents" / "ppo_clip_x.zip"), "--tasks", "5", "-o", str(tmp_path / "v")])
    err = capsys.readouterr().err
    assert rc == 2 and "4 numbers" in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("change, needle", [({"offsets": []}, "AttributeError"), ({"basis": "nope"}, "basis"),
                                            ({"structure": "nope"}, "structure"), ({"weights": ["a"]}, "float")])
def test_malformed_convex_certificate_is_one_line_exit_2(tmp_path, follower_set, capsys, change, needle):
    """A convex certificate JSON from elsewhere with a wrong field: one line naming the file, exit 2."""
    ts_path = tmp_path / "runs.npz"
    follower_set.save(ts_path)
    doc = {"kind": "convex-levels-quadratic", "basis": "quadratic", "structure": "levels", "weights": [0.0] * 15,
           "offsets": {"0": 0.0}, "state_dim": 4, "env": "parking", "family_params": {}, "training": {}}
    doc.update(change)
    (tmp_path / "c.json").write_text(json.dumps(doc))
    rc = main(["check", "--trajectories", str(ts_path), "--certificate", str(tmp_path / "c.json"),
               "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "malformed convex certificate" in err and needle in err, err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("edit", ["header_list", "family_list", "margins_list", "version_text"])
def test_malformed_certificate_header_is_one_line_exit_2(tmp_path, cert_path, follower_set, capsys, edit):
    import torch

    payload = torch.load(cert_path, weights_only=True)
    header = json.loads(payload["header"])
    new = {"header_list": [], "family_list": {**header, "family": []}, "margins_list": {**header, "margins": []},
           "version_text": {**header, "version": "x"}}[edit]
    torch.save({"header": json.dumps(new), "state_dict": payload["state_dict"]}, tmp_path / "bad.pt")
    follower_set.save(tmp_path / "runs.npz")
    rc = main(["check", "--trajectories", str(tmp_path / "runs.npz"), "--certificate", str(tmp_path / "bad.pt"),
               "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "bad.pt" in err and len(err.strip().splitlines()) == 1, err


def test_agent_zip_with_a_non_string_space_type_is_refused_cleanly(tmp_path, parking):
    """A stranger's zip whose observation_space ':type:' is not a string: AgentLoadError, not AttributeError."""
    import zipfile

    from certify.agents import load_agent
    from certify.agents.errors import AgentLoadError

    src = ROOT / "examples" / "agents" / "ppo_clip_x.zip"
    with zipfile.ZipFile(src) as z:
        members = {n: z.read(n) for n in z.namelist()}
    data = json.loads(members["data"])
    data["observation_space"][":type:"] = {"not": "a string"}
    with zipfile.ZipFile(tmp_path / "odd.zip", "w") as z:
        for n, b in members.items():
            z.writestr(n, json.dumps(data) if n == "data" else b)
    with pytest.raises(AgentLoadError, match="observation_space"):
        load_agent(str(tmp_path / "odd.zip"), parking)


def test_check_refuses_trajectories_of_a_different_family_variant(tmp_path, cert_path, capsys):
    """Trajectories made with shift=3 checked against a default-parameter certificate: refused, not mis-scored."""
    import certify
    from certify.policies import ParkingPathFollower
    from certify.rollout import rollout

    variant = certify.make_model("parking", shift=3.0)
    rollout(variant, ParkingPathFollower(variant), [0, 6], seed=0).save(tmp_path / "v.npz")
    rc = main(["check", "--trajectories", str(tmp_path / "v.npz"), "--certificate", str(cert_path),
               "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "shift: 3.0 vs 2.0" in err, err
    same = certify.make_model("parking", shift=2)  # an int equal to the default is the same family
    rollout(same, ParkingPathFollower(same), [0, 6], seed=0).save(tmp_path / "s.npz")
    assert main(["check", "--trajectories", str(tmp_path / "s.npz"), "--certificate", str(cert_path),
                 "-o", str(tmp_path / "ok"), "-q"]) == 0
