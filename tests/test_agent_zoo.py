"""The agent zoo's recipe machinery (benchmarks/agent_zoo.py) in its --quick mode: manifest, skipping, safe loading."""

import json

import pytest

from benchmarks import agent_zoo


@pytest.fixture(scope="module")
def quick_zoo(tmp_path_factory):
    """Two 300-step Car-Parking agents (PPO, SAC) trained into a fresh folder."""
    out = tmp_path_factory.mktemp("zoo")
    rows = agent_zoo.build_zoo("parking", out, quick=True, log=lambda m: None)
    return out, rows


def test_manifest_records_every_agent(quick_zoo):
    from certify.files import sha256_file

    out, rows = quick_zoo
    doc = json.loads((out / agent_zoo.MANIFEST).read_text())
    assert [r["name"] for r in doc["agents"]] == ["ppo-5k-quick", "sac-quick"]
    for row in doc["agents"]:
        assert row["env"] == "parking" and row["seed"] == 0 and row["steps"] == 300
        assert row["algorithm"] in ("PPO", "SAC") and row["seconds"] >= 0
        assert sha256_file(out / row["path"]) == row["sha256"]
        assert row["recipe"]["name"] == row["name"] and row["recipe_hash"]
    assert [a.name for a in agent_zoo.zoo_agents("parking", out)] == ["ppo-5k-quick", "sac-quick"]
    assert agent_zoo.zoo_agents("reacher", out) == []


def test_present_agents_are_skipped_and_stale_ones_retrained(quick_zoo, monkeypatch):
    out, rows = quick_zoo
    trained = []
    monkeypatch.setattr(agent_zoo, "train_recipe", lambda recipe, out, model=None: trained.append(recipe) or
                        pytest.fail("an up-to-date agent was retrained"))
    assert agent_zoo.build_zoo("parking", out, quick=True, log=lambda m: None) == rows
    recipe = agent_zoo.recipes("parking", quick=True)[0]
    assert agent_zoo.up_to_date(rows[0], recipe, out)
    assert not agent_zoo.up_to_date(rows[0], agent_zoo.replace(recipe, seed=1), out)  # another recipe hash


def test_training_is_reproducible(quick_zoo, tmp_path):
    out, rows = quick_zoo
    again = agent_zoo.train_recipe(agent_zoo.recipes("parking", quick=True)[0], tmp_path)
    import zipfile

    with zipfile.ZipFile(out / rows[0].path) as a, zipfile.ZipFile(tmp_path / again.path) as b:
        assert a.read("policy.pth") == b.read("policy.pth")


def test_zoo_zips_load_safely_and_with_stock_sb3(quick_zoo):
    import certify

    out, rows = quick_zoo
    model = certify.make_model("parking")
    for row in rows:
        e = agent_zoo.Evaluation(row.name, "zoo", row.algorithm, row.steps, row.seconds)
        e = agent_zoo.evaluate_agent(str(out / row.path), model, e)
        assert e.safe_load == "ok"
        assert e.goal + e.collision + e.horizon == model.family().n_tasks * agent_zoo.EPISODES
        assert agent_zoo.stock_load(row.algorithm, out / row.path) == "ok"


def test_every_recipe_builds_its_algorithm():
    """Each full recipe's algorithm, env and policy can be constructed (no training)."""
    import certify

    for env in ("parking", "reacher"):
        model = certify.make_model(env)
        for recipe in agent_zoo.recipes(env):
            venv = agent_zoo.make_train_env(recipe, model, agent_zoo.observation_transform(recipe, model))
            agent_zoo.make_algorithm(recipe, venv)
    names = [(r.env, r.name) for r in agent_zoo.RECIPES]
    assert len(names) == len(set(names))
    assert all(sum(r.env == env for r in agent_zoo.RECIPES) >= 8 for env in agent_zoo.ENVS)


@pytest.mark.slow
def test_quick_zoo_on_fetch(tmp_path):
    """SAC + HER on stock FetchReach-v4 and PPO: load safely through certify and with stock SB3 (env=)."""
    pytest.importorskip("gymnasium_robotics")
    rows = agent_zoo.build_zoo("fetch", tmp_path, quick=True, log=lambda m: None)
    evals = agent_zoo.evaluate_env("fetch", tmp_path, rows)
    assert all(e.safe_load == "ok" for e in evals)
    assert [e.stock_load for e in evals if e.source == "zoo"] == ["ok (env=)", "ok"]
