"""The command line's error boundary: user errors are one line and exit 2, certify's own bugs one line and exit 1.

Also what every command shares (``certify.cli.common``): wide tables and progress lines off a
terminal, option values checked at parse time, places to write checked before the work.
"""

from __future__ import annotations

import errno

import pytest

from certify.cli import main, user_path_error

INTERNAL = "(rerun with CERTIFY_DEBUG=1 for the traceback; please report it)"


@pytest.fixture
def no_debug(monkeypatch):
    monkeypatch.delenv("CERTIFY_DEBUG", raising=False)


@pytest.mark.parametrize("error", [KeyError("steps"), ValueError("bad shape"), TypeError("unhashable"),
                                   OSError(errno.ENOENT, "No such file or directory", "/nonexistent/internal.bin")])
def test_an_internal_error_is_one_line_and_exit_1(monkeypatch, capsys, tmp_path, no_debug, error):
    """A library function that fails with an ordinary exception is a bug of certify's, not the user's input."""
    import certify.simulator_rollout

    def broken(*args, **kwargs):
        raise error

    monkeypatch.setattr(certify.simulator_rollout, "rollout_any", broken)
    assert main(["rollout", "--tasks", "0", "-o", str(tmp_path / "r.npz")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"certify: internal error: {type(error).__name__}: ") and err.endswith(INTERNAL), err
    assert not (tmp_path / "r.npz").exists()


def test_certify_debug_re_raises(monkeypatch, tmp_path):
    import certify.simulator_rollout

    def broken(*args, **kwargs):
        raise KeyError("steps")

    monkeypatch.setattr(certify.simulator_rollout, "rollout_any", broken)
    monkeypatch.setenv("CERTIFY_DEBUG", "1")
    with pytest.raises(KeyError, match="steps"):
        main(["rollout", "--tasks", "0", "-o", str(tmp_path / "r.npz")])


def test_certify_debug_re_raises_user_errors_too(monkeypatch):
    from certify.errors import UnknownNameError

    monkeypatch.setenv("CERTIFY_DEBUG", "1")
    with pytest.raises(UnknownNameError):
        main(["rollout", "--env", "nowhere"])


def test_an_oserror_on_a_path_the_user_gave_is_exit_2(monkeypatch, capsys, tmp_path, no_debug):
    """Writing the -o file fails (disk full, say): the user's path, one line naming it, exit 2."""
    import certify.trajectories

    out = tmp_path / "runs" / "r.npz"

    def full(self, path, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(certify.trajectories.TrajectorySet, "save", full)
    assert main(["rollout", "--tasks", "0", "-q", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"certify: error: {out}: No space left on device", err


def test_user_path_error_knows_the_users_paths(tmp_path, monkeypatch):
    monkeypatch.setenv("CERTIFY_CACHE", str(tmp_path / "cache"))
    args = ["check", "--trajectories", str(tmp_path / "in.npz"), "-o", str(tmp_path / "res"), "--tasks=0-4"]

    def err(name):
        return OSError(errno.EACCES, "Permission denied", name)

    assert user_path_error(err(str(tmp_path / "in.npz")), args)  # an input
    assert user_path_error(err(str(tmp_path / "res" / "agents" / "x" / "report.json")), args)  # under -o
    assert user_path_error(err(str(tmp_path / "cache" / "parking.pt")), args)  # the cache folder
    assert not user_path_error(err("/usr/lib/python3/site-packages/x.py"), args)
    assert not user_path_error(OSError(errno.EIO, "I/O error"), args)  # names no file


def test_atomic_writes_name_the_users_file_not_the_temporary_one(tmp_path, monkeypatch):
    """An error while writing the temporary file is reported on the file the user asked for."""
    from certify.files import atomic_path

    target = tmp_path / "report.json"
    with pytest.raises(OSError) as info:
        with atomic_path(target) as tmp:
            raise OSError(errno.ENOSPC, "No space left on device", str(tmp))
    assert info.value.filename == str(target)
    assert list(tmp_path.iterdir()) == []


def test_refusals_in_the_library_are_certify_errors_and_keep_their_builtin_type():
    """Callers that catch ValueError / TypeError keep working; the CLI reports them as the user's errors."""
    from certify.errors import CertifyError
    from certify.rollout import PolicyOutputError
    from certify.tasks import parse_task_range
    from planners.trajopt import TrajOptSettings
    from verifiers.region_runs import parse_box

    for call, builtin in [(lambda: parse_task_range("x"), ValueError),
                          (lambda: TrajOptSettings(goal_shrink=2.0), ValueError),
                          (lambda: parse_box("1/0,0"), ValueError)]:
        with pytest.raises(builtin) as info:
            call()
        assert isinstance(info.value, CertifyError), info.value
    assert issubclass(PolicyOutputError, CertifyError) and issubclass(PolicyOutputError, ValueError)


def test_a_policy_returning_bad_actions_is_the_users_error(tmp_path, capsys, no_debug):
    policy = tmp_path / "bad_policy.py"
    policy.write_text("import numpy as np\n\ndef act(obs):\n    return np.full((len(obs), 2), np.nan)\n")
    assert main(["rollout", "--agent", f"{policy}:act", "--tasks", "0", "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert "non-finite actions" in err and len(err.splitlines()) == 1, err


def test_tables_are_not_cut_to_80_columns_off_a_terminal(tmp_path, capsys, monkeypatch, parking, follower_set,
                                                         cert_path):
    """CI logs: full headers ("solved", "min margin") and min margins with their exponent."""
    monkeypatch.delenv("COLUMNS", raising=False)
    path = tmp_path / "f.npz"
    follower_set.save(path)
    assert main(["check", "--trajectories", str(path), "--certificate", str(cert_path), "-o",
                 str(tmp_path / "res"), "-q"]) == 0
    out = capsys.readouterr().out
    assert "solv…" not in out and "solved" in out and "min margin" in out
    assert "e-0" in out  # the min margins of the later tasks are small numbers, shown with their exponent
    assert max(len(line) for line in out.splitlines()) > 80


def test_progress_lines_off_a_terminal(tmp_path, capsys):
    """Without a terminal a long rollout still says how far it is (stderr); --quiet silences it."""
    assert main(["rollout", "--tasks", "0-3", "-o", str(tmp_path / "r.npz")]) == 0
    assert "rollout path-follower: 4/4" in capsys.readouterr().err
    assert main(["rollout", "--tasks", "0-3", "-q", "-o", str(tmp_path / "q.npz")]) == 0
    assert "rollout" not in capsys.readouterr().err


def test_progress_lines_come_at_a_modest_rate(monkeypatch, capsys):
    from certify.cli import common

    clock = iter([0.0, 1.0, 2.0, 11.0, 12.0, 13.0])
    monkeypatch.setattr(common.time, "monotonic", lambda: next(clock))
    update = common._progress_lines("work", 5)
    for done in range(1, 6):
        update(done)
    lines = capsys.readouterr().err.splitlines()
    assert lines == ["work: 3/5 (11 s)", "work: 5/5 (13 s)"]


def test_output_and_cache_are_checked_before_the_work(tmp_path, capsys, monkeypatch, no_debug, cert_path):
    """A bad -o or cache folder is refused at once, naming the user's path, before any rollout or training."""
    import certify.evaluation
    import certify.simulator_rollout

    def never(*args, **kwargs):
        raise AssertionError("the work started")

    monkeypatch.setattr(certify.simulator_rollout, "rollout_any", never)
    monkeypatch.setattr(certify.evaluation, "oracle_certificate", never)
    blocker = tmp_path / "file"
    blocker.write_text("")
    for argv, needle in [
        (["rollout", "--tasks", "0", "-o", str(blocker / "r.npz")], f"-o {blocker / 'r.npz'}"),
        (["check", "--agent", "scripted:random", "--certificate", str(cert_path), "-o", str(blocker / "res")],
         f"-o {blocker / 'res'}"),
        (["compare", "--agent", "scripted:random", "--certificate", str(cert_path), "-o", str(blocker / "res")],
         f"-o {blocker / 'res'}"),
        (["plan", "--tasks", "0", "-o", str(blocker / "p.npz")], f"-o {blocker / 'p.npz'}"),
        (["train", "--trajectories", str(tmp_path / "nothing.npz"), "-o", str(blocker / "c.pt")],
         f"-o {blocker / 'c.pt'}"),
        (["demo", "-o", str(blocker / "demo")], f"-o {blocker / 'demo'}"),
    ]:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert needle in err and "is a file, not a folder" in err and len(err.splitlines()) == 1, (argv, err)
    monkeypatch.setenv("CERTIFY_CACHE", str(blocker / "cache"))
    assert main(["check", "--agent", "scripted:random", "-o", str(tmp_path / "res")]) == 2
    err = capsys.readouterr().err.strip()
    assert "the cache folder (CERTIFY_CACHE)" in err and str(blocker / "cache") in err, err
    assert not (tmp_path / "res").exists()
