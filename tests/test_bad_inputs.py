"""A sweep of bad inputs across every command: each is one line on stderr, exit status 2, no traceback, no files.

Every case is refused before any planning, training or rollout (or after only tiny work),
so the sweep stays fast. Run as a script to count the outcomes (one line + exit 2,
traceback, silently accepted, other) of the code on ``PYTHONPATH``::

    PYTHONPATH=. python tests/test_bad_inputs.py
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import signal
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest


@dataclass(frozen=True)
class Case:
    """One bad command line: ``argv`` with placeholders ``{name}`` for the assets, ``setup`` a condition."""

    id: str
    argv: tuple[str, ...]
    setup: str = ""  # "no-robotics": gymnasium_robotics is missing; "bad-cache": CERTIFY_CACHE is not writable


def C(id: str, *argv: str, setup: str = "") -> Case:  # noqa: N802 - reads like a table row
    return Case(id, tuple(argv), setup)


SHIPPED = Path(__file__).resolve().parents[1] / "certify" / "agents" / "shipped"
CHECK_T = ("check", "--trajectories", "{traj}", "--certificate", "{cert}", "-o", "{out}")
CHECK_A = ("check", "--agent", "scripted:random", "--certificate", "{cert}", "--tasks", "0-6", "-o", "{out}")
COMPARE = ("compare", "--agent", "scripted:random", "--certificate", "{cert}", "--tasks", "0-6", "-o", "{out}")
ROLLOUT = ("rollout", "--tasks", "0-1", "-o", "{out}/r.npz")
TRAIN = ("train", "--trajectories", "{traj}", "-o", "{out}/c.pt")
PLAN = ("plan", "--tasks", "0", "-o", "{out}/p.npz")
VERIFY = ("verify", "--certificate", "{cert}", "--trajectories", "{traj}", "--tasks", "5", "-o", "{out}")
DEMO = ("demo", "--tasks", "0-6", "--episodes", "1", "--oracle-episodes", "1", "-o", "{out}")
TRAIN_AGENT = ("train-agent", "--variant", "clip-x", "--timesteps", "64", "--eval-episodes", "0", "-o",
               "{out}/a.zip")

BENCH = ("benchmark", "--env", "parking", "--quick", "-o", "{out}")
REPAIR = ("repair", "--env", "parking", "--tasks", "5-6", "-o", "{out}/r.zip")

CASES = [
    # agents, benchmark, repair
    C("agents-env-bogus", "agents", "--env", "nope"),
    C("benchmark-env-bogus", "benchmark", "--env", "nope", "-o", "{out}"),
    C("benchmark-repetitions-zero", *BENCH, "--repetitions", "0"),
    C("benchmark-agent-missing", *BENCH, "--agent", "{out}/nope.zip"),
    C("repair-agent-missing", *REPAIR, "--agent", "{out}/nope.zip"),
    C("repair-rounds-negative", *REPAIR, "--agent", "{ppo}", "--rounds", "-1"),
    C("repair-algorithm-cannot-be-tuned", *REPAIR, "--agent", "{ars}"),
    # check, trajectories
    C("check-fail-over-nan", *CHECK_T, "--fail-over", "nan"),
    C("check-fail-over-negative", *CHECK_T, "--fail-over", "-5"),
    C("check-fail-over-above-100", *CHECK_T, "--fail-over", "150"),
    C("check-threshold-nan", *CHECK_T, "--threshold", "nan"),
    C("check-threshold-above-100", *CHECK_T, "--threshold", "101"),
    C("check-empty-set", "check", "--trajectories", "{empty}", "--certificate", "{cert}", "-o", "{out}"),
    C("check-tasks-not-in-set", *CHECK_T, "--tasks", "50-60"),
    C("check-feed-with-mlp", *CHECK_T, "--feed", "single"),
    C("check-feed-bogus-lstm", "check", "--trajectories", "{traj}", "--certificate", "{lstm}", "--feed", "both",
      "-o", "{out}"),
    C("check-format-bogus", *CHECK_T, "--format", "xml"),
    C("check-missing-trajectories", "check", "--trajectories", "{tmp}/none.npz", "--certificate", "{cert}",
      "-o", "{out}"),
    C("check-not-an-npz", "check", "--trajectories", "{text}", "--certificate", "{cert}", "-o", "{out}"),
    C("check-missing-certificate", "check", "--trajectories", "{traj}", "--certificate", "{tmp}/none.pt",
      "-o", "{out}"),
    C("check-garbage-certificate", "check", "--trajectories", "{traj}", "--certificate", "{text}", "-o", "{out}"),
    C("check-no-certificate", "check", "--trajectories", "{traj}", "-o", "{out}"),
    C("check-other-env-trajectories", "check", "--trajectories", "{reacher}", "--certificate", "{cert}",
      "-o", "{out}"),
    C("check-both-sources", "check", "--trajectories", "{traj}", "--agent", "scripted:random", "-o", "{out}"),
    C("check-output-under-a-file", "check", "--trajectories", "{traj}", "--certificate", "{cert}", "-o",
      "{text}/out"),
    C("check-episodes-with-trajectories", *CHECK_T, "--episodes", "3"),
    # check, agent
    C("check-seed-negative", *CHECK_A, "--seed", "-1"),
    C("check-episodes-zero", *CHECK_A, "--episodes", "0"),
    C("check-tasks-empty", "check", "--agent", "scripted:random", "--certificate", "{cert}", "--tasks", "",
      "-o", "{out}"),
    C("check-tasks-huge", "check", "--agent", "scripted:random", "--certificate", "{cert}", "--tasks",
      "0-100000", "-o", "{out}"),
    C("check-tasks-garbage", "check", "--agent", "scripted:random", "--certificate", "{cert}", "--tasks", "a-b",
      "-o", "{out}"),
    C("check-agent-feed-mlp", *CHECK_A, "--feed", "single"),
    C("check-missing-zip", "check", "--agent", "{tmp}/none.zip", "--certificate", "{cert}", "-o", "{out}"),
    C("check-scripted-bogus", "check", "--agent", "scripted:nope", "--certificate", "{cert}", "-o", "{out}"),
    C("check-oracle-bogus", "check", "--agent", "oracle:nope", "--certificate", "{cert}", "-o", "{out}"),
    C("check-env-bogus", "check", "--agent", "scripted:random", "--env", "nowhere", "-o", "{out}"),
    C("check-env-fetch-no-robotics", "check", "--agent", "scripted:random", "--env", "fetch", "-o", "{out}",
      setup="no-robotics"),
    C("check-cache-not-writable", "check", "--agent", "scripted:random", "--tasks", "0-6", "-o", "{out}",
      setup="bad-cache"),
    C("check-output-under-a-file-agent", "check", "--agent", "scripted:random", "--certificate", "{cert}",
      "--tasks", "0-6", "-o", "{text}/out"),
    C("check-fail-over-no-test-tasks", "check", "--agent", "scripted:random", "--certificate", "{cert}",
      "--tasks", "0-2", "--fail-over", "5", "-o", "{out}"),
    C("check-zoo-folder-missing", "check", "-f", "{tmp}/nologs", "--algo", "ppo", "--env", "parking",
      "--certificate", "{cert}", "-o", "{out}"),
    C("check-agent-and-folder", "check", "--agent", "scripted:random", "-f", "{tmp}", "--algo", "ppo",
      "--certificate", "{cert}", "-o", "{out}"),
    C("check-certificate-of-other-env", "check", "--agent", "scripted:random", "--env", "reacher",
      "--certificate", "{cert}", "--tasks", "0-1", "-o", "{out}"),
    # train
    C("train-seed-negative", *TRAIN, "--seed", "-1"),
    C("train-model-bogus", *TRAIN, "--model", "gru"),
    C("train-param-bogus", *TRAIN, "--param", "free"),
    C("train-feed-with-mlp", *TRAIN, "--feed", "concatenated"),
    C("train-max-steps-zero", *TRAIN, "--max-steps", "0"),
    C("train-min-over-max", *TRAIN, "--min-steps", "10", "--max-steps", "5"),
    C("train-empty-set", "train", "--trajectories", "{empty}", "-o", "{out}/c.pt"),
    C("train-missing-set", "train", "--trajectories", "{tmp}/none.npz", "-o", "{out}/c.pt"),
    C("train-tasks-not-in-set", *TRAIN, "--tasks", "50-60"),
    C("train-unsolved-mlp", "train", "--trajectories", "{unsolved}", "-o", "{out}/c.pt"),
    C("train-unsolved-convex", "train", "--trajectories", "{unsolved}", "--model", "convex", "-o", "{out}/c.json"),
    C("train-output-under-a-file", "train", "--trajectories", "{traj}", "-o", "{text}/c.pt"),
    C("train-env-fetch-no-robotics", *TRAIN, "--env", "fetch", setup="no-robotics"),
    C("train-env-other", *TRAIN, "--env", "reacher"),
    # plan
    C("plan-set-not-a-number", *PLAN, "--set", "max_iter=abc"),
    C("plan-set-negative", *PLAN, "--set", "max_iter=-5"),
    C("plan-set-no-value", *PLAN, "--set", "max_iter"),
    C("plan-set-unknown", *PLAN, "--set", "bogus=1"),
    C("plan-seed-negative", *PLAN, "--seed", "-1"),
    C("plan-episodes-zero", *PLAN, "--episodes", "0"),
    C("plan-tasks-huge", "plan", "--tasks", "0-100000", "-o", "{out}/p.npz"),
    C("plan-planner-bogus", *PLAN, "--planner", "astar"),
    C("plan-env-fetch-no-robotics", *PLAN, "--env", "fetch", setup="no-robotics"),
    C("plan-output-under-a-file", "plan", "--tasks", "0", "-o", "{text}/p.npz"),
    C("plan-tasks-garbage", "plan", "--tasks", "x", "-o", "{out}/p.npz"),
    # rollout
    C("rollout-seed-negative", *ROLLOUT, "--seed", "-1"),
    C("rollout-episodes-zero", *ROLLOUT, "--episodes", "0"),
    C("rollout-policy-bogus", *ROLLOUT, "--policy", "wander"),
    C("rollout-agent-and-policy", *ROLLOUT, "--agent", "scripted:random", "--policy", "random"),
    C("rollout-tasks-huge", "rollout", "--tasks", "0-100000", "-o", "{out}/r.npz"),
    C("rollout-tasks-empty", "rollout", "--tasks", "", "-o", "{out}/r.npz"),
    C("rollout-stochastic-without-agent", *ROLLOUT, "--stochastic"),
    C("rollout-env-fetch-no-robotics", *ROLLOUT, "--env", "fetch", setup="no-robotics"),
    C("rollout-output-under-a-file", "rollout", "--tasks", "0-1", "-o", "{text}/r.npz"),
    C("rollout-zoo-folder-missing", "rollout", "-f", "{tmp}/nologs", "--algo", "ppo", "--env", "parking",
      "-o", "{out}/r.npz"),
    # compare
    C("compare-seed-negative", *COMPARE, "--seed", "-1"),
    C("compare-threshold-nan", *COMPARE, "--threshold", "nan"),
    C("compare-episodes-zero", *COMPARE, "--episodes", "0"),
    C("compare-no-agent", "compare", "--certificate", "{cert}", "-o", "{out}"),
    C("compare-tasks-huge", "compare", "--agent", "scripted:random", "--certificate", "{cert}", "--tasks",
      "0-100000", "-o", "{out}"),
    C("compare-env-fetch-no-robotics", "compare", "--agent", "scripted:random", "--env", "fetch", "-o", "{out}",
      setup="no-robotics"),
    C("compare-output-under-a-file", *COMPARE[:-1], "{text}/out"),
    C("compare-cache-not-writable", "compare", "--agent", "scripted:random", "--tasks", "0-6", "-o", "{out}",
      setup="bad-cache"),
    # verify
    C("verify-radius-negative", *VERIFY, "--region", "tube:-1"),
    C("verify-radius-nan", *VERIFY, "--region", "tube:nan"),
    C("verify-radius-text", *VERIFY, "--region", "tube:abc"),
    C("verify-region-bogus", *VERIFY, "--region", "ball:1"),
    C("verify-box-wrong-size", *VERIFY, "--region", "box:0,0/1,1", "--agent", "scripted:random"),
    C("verify-env-other", *VERIFY, "--region", "tube:0.01", "--env", "reacher"),
    C("verify-other-env-trajectories", "verify", "--certificate", "{cert}", "--trajectories", "{reacher}",
      "--region", "tube:0.01", "-o", "{out}"),
    C("verify-conditions-bogus", *VERIFY, "--region", "tube:0.01", "--conditions", "4"),
    C("verify-bounds-bogus", *VERIFY, "--region", "tube:0.01", "--bounds", "exact"),
    C("verify-seed-negative", *VERIFY, "--region", "tube:0.01", "--seed", "-1"),
    C("verify-timeout-nan", *VERIFY, "--region", "tube:0.01", "--timeout", "nan"),
    C("verify-lstm", "verify", "--certificate", "{lstm}", "--trajectories", "{traj}", "--region", "tube:0.01",
      "-o", "{out}"),
    C("verify-env-fetch-no-robotics", *VERIFY, "--region", "tube:0.01", "--env", "fetch", setup="no-robotics"),
    C("verify-output-under-a-file", "verify", "--certificate", "{cert}", "--trajectories", "{traj}", "--tasks",
      "5", "--region", "tube:0.01", "-o", "{text}/out"),
    # demo
    C("demo-seed-negative", *DEMO, "--seed", "-1"),
    C("demo-threshold-nan", *DEMO, "--threshold", "nan"),
    C("demo-planner-bogus", *DEMO, "--planner", "astar"),
    C("demo-tasks-huge", "demo", "--tasks", "0-100000", "-o", "{out}"),
    C("demo-env-fetch-no-robotics", *DEMO, "--env", "fetch", setup="no-robotics"),
    C("demo-output-under-a-file", *DEMO[:-1], "{text}/out"),
    # train-agent
    C("train-agent-timesteps-zero", *TRAIN_AGENT, "--timesteps", "0"),
    C("train-agent-seed-negative", *TRAIN_AGENT, "--seed", "-1"),
    C("train-agent-variant-bogus", "train-agent", "--variant", "fast", "-o", "{out}/a.zip"),
    C("train-agent-not-a-zip", "train-agent", "--variant", "clip-x", "-o", "{out}/a.txt"),
    C("train-agent-env-fetch-no-robotics", *TRAIN_AGENT, "--env", "fetch", setup="no-robotics"),
    C("train-agent-output-under-a-file", "train-agent", "--variant", "clip-x", "--timesteps", "64",
      "--eval-episodes", "0", "-o", "{text}/a.zip"),
]

# what each refusal must name (a part of its one line)
NEEDLES = {
    "agents-env-bogus": "unknown environment 'nope'",
    "benchmark-env-bogus": "unknown environment 'nope'",
    "benchmark-repetitions-zero": "'--repetitions'",
    "benchmark-agent-missing": "nope.zip: no such agent file",
    "repair-agent-missing": "nope.zip: no such file",
    "repair-rounds-negative": "'--rounds'",
    "repair-algorithm-cannot-be-tuned": "ARS agent cannot be fine-tuned",
    "check-fail-over-nan": "'--fail-over': nan is not a finite number",
    "check-fail-over-negative": "'--fail-over': -5 is below 0",
    "check-fail-over-above-100": "'--fail-over': 150 is above 100",
    "check-threshold-nan": "'--threshold': nan is not a finite number",
    "check-threshold-above-100": "'--threshold': 101 is above 100",
    "check-empty-set": "holds no trajectory",
    "check-tasks-not-in-set": "--tasks 50-60",
    "check-feed-with-mlp": "--feed single: the feeding applies to LSTM certificates",
    "check-feed-bogus-lstm": "'--feed'",
    "check-format-bogus": "--format",
    "check-missing-trajectories": "none.npz: no such trajectory file",
    "check-not-an-npz": "not a readable trajectory",
    "check-missing-certificate": "none.pt: no such certificate file",
    "check-garbage-certificate": "not a certificate file",
    "check-no-certificate": "--trajectories needs --certificate",
    "check-other-env-trajectories": "environment 'reacher', the certificate of 'parking'",
    "check-both-sources": "exactly one of",
    "check-output-under-a-file": "-o ",
    "check-episodes-with-trajectories": "--episodes: only with --agent",
    "check-seed-negative": "'--seed'",
    "check-episodes-zero": "'--episodes'",
    "check-tasks-empty": "--tasks",
    "check-tasks-huge": "--tasks",
    "check-tasks-garbage": "--tasks",
    "check-agent-feed-mlp": "--feed single",
    "check-missing-zip": "none.zip",
    "check-scripted-bogus": "unknown scripted policy 'nope'",
    "check-oracle-bogus": "unknown planner 'nope'",
    "check-env-bogus": "unknown environment 'nowhere'",
    "check-env-fetch-no-robotics": "pip install 'certify[robotics]'",
    "check-cache-not-writable": "CERTIFY_CACHE",
    "check-output-under-a-file-agent": "-o ",
    "check-fail-over-no-test-tasks": "--fail-over",
    "check-zoo-folder-missing": "no such log folder",
    "check-agent-and-folder": "give the agent once",
    "check-certificate-of-other-env": "a certificate of environment 'parking', not 'reacher'",
    "train-seed-negative": "'--seed'",
    "train-model-bogus": "lstm, mlp, convex",
    "train-param-bogus": "--param",
    "train-feed-with-mlp": "--feed concatenated",
    "train-max-steps-zero": "'--max-steps'",
    "train-min-over-max": "--min-steps (10) exceeds --max-steps (5)",
    "train-empty-set": "no trajectory",
    "train-missing-set": "no such trajectory file",
    "train-tasks-not-in-set": "no trajectory of tasks 50..60",
    "train-unsolved-mlp": "trajectories that solve their tasks",
    "train-unsolved-convex": "trajectories that solve their tasks",
    "train-output-under-a-file": "-o ",
    "train-env-fetch-no-robotics": "pip install 'certify[robotics]'",
    "train-env-other": "--env reacher: the trajectories are of environment 'parking'",
    "plan-set-not-a-number": "--set max_iter=abc: max_iter takes an integer",
    "plan-set-negative": "--set max_iter=-5",
    "plan-set-no-value": "--set",
    "plan-set-unknown": "--set: unknown planner setting(s) bogus",
    "plan-seed-negative": "'--seed'",
    "plan-episodes-zero": "'--episodes'",
    "plan-tasks-huge": "--tasks",
    "plan-planner-bogus": "unknown planner 'astar'",
    "plan-env-fetch-no-robotics": "pip install 'certify[robotics]'",
    "plan-output-under-a-file": "-o ",
    "plan-tasks-garbage": "--tasks",
    "rollout-seed-negative": "'--seed'",
    "rollout-episodes-zero": "'--episodes'",
    "rollout-policy-bogus": "unknown scripted policy 'wander'",
    "rollout-agent-and-policy": "not both",
    "rollout-tasks-huge": "--tasks",
    "rollout-tasks-empty": "--tasks",
    "rollout-stochastic-without-agent": "--stochastic",
    "rollout-env-fetch-no-robotics": "pip install 'certify[robotics]'",
    "rollout-output-under-a-file": "-o ",
    "rollout-zoo-folder-missing": "no such log folder",
    "compare-seed-negative": "'--seed'",
    "compare-threshold-nan": "'--threshold'",
    "compare-episodes-zero": "'--episodes'",
    "compare-no-agent": "at least one --agent",
    "compare-tasks-huge": "--tasks",
    "compare-env-fetch-no-robotics": "pip install 'certify[robotics]'",
    "compare-output-under-a-file": "-o ",
    "compare-cache-not-writable": "CERTIFY_CACHE",
    "verify-radius-negative": "--region tube:-1",
    "verify-radius-nan": "--region tube:nan",
    "verify-radius-text": "--region tube:abc",
    "verify-region-bogus": "--region ball:1",
    "verify-box-wrong-size": "SB3 zip",
    "verify-env-other": "--env reacher: the certificate",
    "verify-other-env-trajectories": "are of environment 'reacher', the certificate of 'parking'",
    "verify-conditions-bogus": "--conditions",
    "verify-bounds-bogus": "--bounds",
    "verify-seed-negative": "'--seed'",
    "verify-timeout-nan": "'--timeout'",
    "verify-lstm": "MLP certificates",
    "verify-env-fetch-no-robotics": "--env fetch",  # the mismatch with the parking certificate comes first
    "verify-output-under-a-file": "-o ",
    "demo-seed-negative": "'--seed'",
    "demo-threshold-nan": "'--threshold'",
    "demo-planner-bogus": "--planner",
    "demo-tasks-huge": "--tasks",
    "demo-env-fetch-no-robotics": "pip install 'certify[robotics]'",
    "demo-output-under-a-file": "-o ",
    "train-agent-timesteps-zero": "'--timesteps'",
    "train-agent-seed-negative": "'--seed'",
    "train-agent-variant-bogus": "unknown agent variant 'fast'",
    "train-agent-not-a-zip": "must end in .zip",
    "train-agent-env-fetch-no-robotics": "pip install 'certify[robotics]'",
    "train-agent-output-under-a-file": "-o ",
}


# --- the assets the cases name ---------------------------------------------------------------------------------
def make_assets(folder: Path) -> dict[str, str]:
    """Small files of every kind the cases need, in ``folder``: certificates, trajectory sets, a text file."""
    import certify
    from certify.certificates import train_certificate
    from certify.policies import ParkingPathFollower, RandomPolicy
    from certify.rollout import rollout
    from certify.simulator_rollout import rollout_any

    folder.mkdir(parents=True, exist_ok=True)
    parking = certify.make_model("parking")
    follower = rollout(parking, ParkingPathFollower(parking), range(8), episodes=1, seed=0)
    train = follower.select(follower.task_index < 5)
    paths = {"tmp": folder, "traj": folder / "follower.npz", "cert": folder / "cert.pt",
             "lstm": folder / "lstm.pt", "empty": folder / "empty.npz", "unsolved": folder / "random.npz",
             "reacher": folder / "reacher.npz", "text": folder / "notes.txt",
             "ppo": SHIPPED / "ppo_time.zip", "ars": SHIPPED / "parking_ars_linear.zip"}
    follower.save(paths["traj"])
    for network, path in (("mlp", paths["cert"]), ("lstm", paths["lstm"])):
        cert, _ = train_certificate(train, parking.family(), model=network, seed=0, max_steps=20, min_steps=0)
        cert.save(path)
    follower.select(np.zeros(len(follower), dtype=bool)).save(paths["empty"])
    random = rollout(parking, RandomPolicy(parking.action_dim, 0), range(5), episodes=1, seed=0)
    assert not random.solved.any()
    random.save(paths["unsolved"])
    reacher = certify.make_model("reacher")
    rollout_any(reacher, RandomPolicy(reacher.action_dim, 0), [0, 5], episodes=1, seed=0).save(paths["reacher"])
    paths["text"].write_text("not a certify file\n")
    return {k: str(v) for k, v in paths.items()}


@contextlib.contextmanager
def condition(setup: str, folder: Path) -> Iterator[None]:
    """The case's condition: the robotics extra missing, or a cache folder that cannot be created."""
    import os

    saved_env = os.environ.get("CERTIFY_CACHE")
    saved_find, saved_module = importlib.util.find_spec, sys.modules.get("gymnasium_robotics")
    try:
        if setup == "no-robotics":
            def find_spec(name, *args, **kwargs):
                return None if name.split(".")[0] == "gymnasium_robotics" else saved_find(name, *args, **kwargs)

            importlib.util.find_spec = find_spec
            sys.modules["gymnasium_robotics"] = None  # type: ignore[assignment]  # import raises ImportError
        elif setup == "bad-cache":
            os.environ["CERTIFY_CACHE"] = str(folder / "notes.txt" / "cache")
        yield
    finally:
        importlib.util.find_spec = saved_find
        if saved_module is None:
            sys.modules.pop("gymnasium_robotics", None)
        else:
            sys.modules["gymnasium_robotics"] = saved_module
        if saved_env is None:
            os.environ.pop("CERTIFY_CACHE", None)
        else:
            os.environ["CERTIFY_CACHE"] = saved_env


def argv_of(case: Case, assets: dict[str, str], out: Path) -> list[str]:
    return [a.format(out=out, **assets) for a in case.argv]


@pytest.fixture(scope="module")
def assets(tmp_path_factory) -> dict[str, str]:
    return make_assets(tmp_path_factory.mktemp("bad-input-assets"))


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_one_line_and_exit_2(case, assets, tmp_path, capsys):
    from certify.cli import main

    out = tmp_path / "out"
    with condition(case.setup, Path(assets["tmp"])):
        code = main(argv_of(case, assets, out))
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert code == 2, (code, err, captured.out[-2000:])
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    assert err.startswith("certify: error:"), err
    assert NEEDLES[case.id] in err, err
    assert not out.exists() or not any(out.iterdir()), sorted(out.rglob("*"))


def test_the_sweep_covers_every_command():
    from certify.cli import COMMANDS

    covered = {c.argv[0].replace("-", "_") for c in CASES}
    assert covered == set(COMMANDS) and len(CASES) >= 50
    assert set(NEEDLES) == {c.id for c in CASES}


# --- the counts (python tests/test_bad_inputs.py) ---------------------------------------------------------------
class _Timeout(Exception):
    pass


def classify(case: Case, assets: dict[str, str], out: Path, limit_s: int = 60) -> tuple[str, str]:
    """(outcome, stderr) of one case: "one line + exit 2", "traceback", "silently accepted" or "other"."""
    from certify.cli import main

    def alarm(*_):
        raise _Timeout

    err, std = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(limit_s)
    try:
        with condition(case.setup, Path(assets["tmp"])), contextlib.redirect_stderr(err), \
                contextlib.redirect_stdout(std):
            code = main(argv_of(case, assets, out))
    except _Timeout:
        return "silently accepted", f"(still running after {limit_s} s)"
    except BaseException as e:  # noqa: BLE001 - a traceback is what is being counted
        return "traceback", f"{type(e).__name__}: {e}"
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    text = err.getvalue().strip()
    left = out.exists() and any(out.iterdir())
    if "Traceback" in text:
        return "traceback", text.splitlines()[-1]
    if code == 2 and len(text.splitlines()) == 1 and not left:
        return "one line + exit 2", text
    if code == 0:
        return "silently accepted", text
    return "other", f"exit {code}, {len(text.splitlines())} stderr lines, files left: {left}: {text[-300:]}"


if __name__ == "__main__":
    import os
    import tempfile
    from collections import Counter

    os.environ.setdefault("CERTIFY_CACHE", tempfile.mkdtemp(prefix="certify-sweep-cache-"))
    root = Path(tempfile.mkdtemp(prefix="certify-sweep-"))
    assets = make_assets(root / "assets")
    counts: Counter = Counter()
    for k, case in enumerate(CASES):
        outcome, text = classify(case, assets, root / f"out{k}")
        counts[outcome] += 1
        print(f"{outcome:18s} {case.id}: {' '.join(text.split())[:220]}", flush=True)
    print(dict(counts), f"of {len(CASES)}")
