"""Region runs end to end on Car-Parking: a trained MLP certificate, tubes, verify.json and the picture."""

import json

import numpy as np
import pytest
import torch

from verifiers.box_conditions import NetworkPolicy, from_certificate
from verifiers.region_runs import (
    RunSettings,
    parse_box,
    plot_regions,
    regions_from_spec,
    run_regions,
    write_verify_json,
)
from verifiers.regions import SearchSettings


@pytest.fixture(scope="module")
def trained(parking, follower_set):
    from certify.certificates import train_certificate

    train = follower_set.select(follower_set.task_index < 5)
    cert, _ = train_certificate(train, parking.family(), model="mlp", param="structured", seed=0)
    return cert, train


def test_adapter_matches_the_certificate(trained, follower_set):
    cert, _ = trained
    lc = from_certificate(cert)
    for i in (0, 3, 6):
        s = follower_set.states[:100]
        assert np.allclose(lc.values(s, i), cert.values_at(s, i), atol=1e-6)
        with torch.no_grad():
            assert np.allclose(lc.torch_values(torch.as_tensor(s), i).numpy(), cert.values_at(s, i), atol=1e-6)


def test_adapter_matches_a_paper_certificate(parking, follower_set):
    from certify.certificates import train_certificate

    train = follower_set.select(follower_set.task_index < 5)
    cert, _ = train_certificate(train, parking.family(), model="mlp", param="paper", seed=0, max_steps=50,
                                min_steps=0)
    lc = from_certificate(cert)
    s = follower_set.states[::7]
    for i in (0, 6):
        assert np.allclose(lc.values(s, i), cert.values_at(s, i), atol=1e-5)


def test_tubes_get_verdicts_and_witnesses_recheck(trained, parking, tmp_path):
    cert, train = trained
    lc = from_certificate(cert)
    regions = regions_from_spec("tube:0.02", [0], parking.family(), trajectories=train)[::6]
    records = run_regions(lc, parking, regions, settings=RunSettings(search=SearchSettings(timeout_s=5)))
    assert len(records) == len(regions) and all(r.status in ("verified", "falsified", "unknown", "timeout")
                                                for r in records)
    assert sum(r.status == "verified" for r in records) >= len(records) // 2  # an oracle-trained certificate
    for r in records:
        if r.status == "falsified":
            s = np.array(r.witness)
            assert np.all(s >= np.array(r.low)) and np.all(s <= np.array(r.high))
            nxt = parking.step(s[None], np.array([r.witness_action]))
            real = cert.values_at(s[None], 0)[0] - cert.values_at(nxt, 0)[0] - cert.eps(0)
            assert real <= 1e-6 and r.margin <= 0
    out = write_verify_json(records, tmp_path / "verify.json", {"env": "parking"})
    doc = json.loads(out.read_text())
    assert doc["summary"]["regions"] == len(records)
    assert set(doc["regions"][0]) >= {"task", "low", "high", "action", "condition", "status", "lower_bound",
                                      "boxes", "time_s", "witness"}
    assert plot_regions(records, tmp_path / "regions.png").stat().st_size > 1000


def test_start_regions_with_a_policy_and_angle_wrap_guard(trained, parking):
    cert, _ = trained
    torch.manual_seed(0)
    policy = NetworkPolicy(torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.Tanh(), torch.nn.Linear(8, 2)).double())
    regions = regions_from_spec("start", [0], parking.family(), has_agent=True)
    assert regions[0].low.tolist() == [-12.5, 2.25, -0.05, 0.0]
    recs = run_regions(from_certificate(cert), parking, regions, agent=policy,
                       settings=RunSettings(search=SearchSettings(timeout_s=2, max_boxes=2000)))
    assert recs[0].status in ("verified", "falsified", "unknown", "timeout") and recs[0].action == "agent"
    wrapped = regions_from_spec("box:-12,2,3.0,0/-11,3,3.2,1", [0], parking.family(), has_agent=True)
    rec = run_regions(from_certificate(cert), parking, wrapped, agent=policy)[0]
    assert rec.status == "unknown" and rec.boxes == 0


def test_region_specs_are_validated(parking):
    with pytest.raises(ValueError, match="trajectory set"):
        regions_from_spec("tube:0.1", [0], parking.family())
    with pytest.raises(ValueError, match="agent"):
        regions_from_spec("start", [0], parking.family())
    with pytest.raises(ValueError, match="unknown region"):
        regions_from_spec("ball:1", [0], parking.family())
    with pytest.raises(ValueError, match="LOW/HIGH"):
        parse_box("1,2")
    assert parse_box("0,1/2,3")[1].tolist() == [2.0, 3.0]


def test_condition_3_on_task_boundaries_is_falsified_for_a_task_blind_certificate(parking):
    """C(s, i) = 1 - 0.01 x for every task: it decreases along each trajectory, so the goal's value (about 1)
    lies below the next start's (about 1.2) and condition 3 fails; a re-checked pair (s, t) is reported."""
    from verifiers.bounds import ElementwiseAffine
    from verifiers.box_conditions import LayeredCertificate
    from verifiers.region_runs import run_boundary

    def layers(i):
        w = torch.nn.Linear(4, 1).double().requires_grad_(False)
        with torch.no_grad():
            w.weight.copy_(torch.tensor([[-0.01, 0.0, 0.0, 0.0]]))
            w.bias.zero_()
        return [w, ElementwiseAffine([1.0], [1.0])]

    rec = run_boundary(LayeredCertificate(layers, lambda i: 0.0), parking, [3])[0]
    assert rec.status == "falsified" and rec.margin <= 0 and len(rec.witness) == 4 and len(rec.witness_next) == 4
    assert rec.cert_value - rec.next_cert_value == pytest.approx(rec.margin)


def test_regions_across_the_wrap_are_refused_by_the_certificates_own_domain_check(trained, parking):
    cert, _ = trained
    lc = from_certificate(cert)
    assert lc.valid_on(np.array([-12, 2, -0.1, 0.0]), np.array([-11, 3, 0.1, 1.0]), 0)
    assert not lc.valid_on(np.array([-12, 2, 3.0, 0.0]), np.array([-11, 3, 3.3, 1.0]), 0)  # theta crosses pi
    settings = RunSettings(angle_margin=0.0)  # the angle guard off: the domain check still refuses
    regions = regions_from_spec("box:-12,2,3.0,0/-11,3,3.3,1", [0], parking.family(), has_agent=True)
    policy = NetworkPolicy(torch.nn.Sequential(torch.nn.Linear(4, 2)).double())
    rec = run_regions(lc, parking, regions, agent=policy, settings=settings)[0]
    assert rec.status == "unknown" and rec.boxes == 0
