"""certify train: refusals that match the neural and convex models, options that apply to LSTMs only."""

from __future__ import annotations

import pytest

from certify.cli import main


@pytest.fixture(scope="module")
def sets(tmp_path_factory, parking, follower_set):
    from certify.policies import RandomPolicy
    from certify.rollout import rollout

    d = tmp_path_factory.mktemp("train-sets")
    follower_set.save(d / "follower.npz")
    rollout(parking, RandomPolicy(parking.action_dim, 0), range(5), seed=0).save(d / "random.npz")
    return d


@pytest.mark.parametrize("model", ["mlp", "convex"])
def test_a_set_that_does_not_solve_its_tasks_is_refused_by_every_model(sets, tmp_path, capsys, model):
    """--model convex wrote a conflicts file and exited 1 where the neural models refuse the set."""
    assert main(["train", "--trajectories", str(sets / "random.npz"), "--model", model, "-o",
                 str(tmp_path / "c.out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "trajectories that solve their tasks" in err and len(err.splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("model", ["mlp", "convex"])
def test_feed_is_for_lstm_only(sets, tmp_path, capsys, model):
    assert main(["train", "--trajectories", str(sets / "follower.npz"), "--model", model, "--feed", "concatenated",
                 "-o", str(tmp_path / "c.pt")]) == 2
    assert f"--feed concatenated: the feeding applies to LSTM certificates (--model lstm), not --model {model}" \
        in capsys.readouterr().err


def test_unknown_model_lists_every_choice(sets, tmp_path, capsys):
    assert main(["train", "--trajectories", str(sets / "follower.npz"), "--model", "gru", "-o",
                 str(tmp_path / "c.pt")]) == 2
    assert "choose one of: lstm, mlp, convex" in capsys.readouterr().err


def test_seed_must_be_non_negative(sets, tmp_path, capsys):
    assert main(["train", "--trajectories", str(sets / "follower.npz"), "--seed", "-1", "-o",
                 str(tmp_path / "c.pt")]) == 2
    assert "'--seed'" in capsys.readouterr().err
