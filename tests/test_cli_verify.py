"""certify verify: tubes around a trajectory set, verify.json and the picture; LSTM certificates refused."""

import json

import pytest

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
    assert main(base + ["--region", "tube:0.1", "--trajectories", str(files / "one.npz"), "--conditions", "3"]) == 2
    assert "conditions 1 and 2" in capsys.readouterr().err
