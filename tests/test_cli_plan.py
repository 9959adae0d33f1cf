"""certify plan: planner settings are checked before planning; --quiet."""

from __future__ import annotations

import pytest

from certify.cli import main


@pytest.mark.parametrize("setting,needle", [
    ("max_iter=abc", "--set max_iter=abc: max_iter takes an integer"),  # an Ipopt RuntimeError traceback before
    ("max_iter=-5", "--set max_iter=-5: max_iter takes a finite number >= 0"),
    ("tol=nan", "--set tol=nan: tol takes a finite number >= 0"),
    ("max_cpu_time=fast", "--set max_cpu_time=fast: max_cpu_time takes a number"),
    ("goal_shrink=3", "--set: goal_shrink must lie in (0, 1]"),
    ("bogus=1", "--set: unknown planner setting(s) bogus"),
])
def test_bad_planner_settings_are_one_line_naming_the_setting(tmp_path, capsys, setting, needle):
    assert main(["plan", "--tasks", "0", "--set", setting, "-o", str(tmp_path / "p.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "p.npz").exists()


def test_good_settings_plan(tmp_path, capsys):
    assert main(["plan", "--tasks", "0", "--set", "max_iter=300", "--set", "tol=1e-6", "-q",
                 "-o", str(tmp_path / "p.npz")]) == 0
    captured = capsys.readouterr()
    assert (tmp_path / "p.npz").is_file() and "planning" not in captured.err


def test_plan_seed_must_be_non_negative(tmp_path, capsys):
    """``--seed -1`` failed inside numpy with a message that did not name the option."""
    assert main(["plan", "--tasks", "0", "--seed", "-1"]) == 2
    assert "'--seed'" in capsys.readouterr().err
