
from certify.cli import main
from certify.trajectories import TrajectorySet


def test_rollout_writes_a_trajectory_set(tmp_path, capsys):
    out = tmp_path / "runs.npz"
    assert main(["rollout", "--env", "parking", "--tasks", "0-1,6", "--episodes", "2", "-o", str(out)]) == 0
    ts = TrajectorySet.load(out)
    assert ts.task_index.tolist() == [0, 0, 1, 1, 6, 6] and ts.solved.all()
    assert "solved 6/6" in capsys.readouterr().out


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    for argv, needle in [
        (["rollout", "--env", "nowhere"], "unknown environment 'nowhere'"),
        (["rollout", "--tasks", "9-2"], "--tasks"),
        (["rollout", "--policy", "magic"], "unknown scripted policy"),
        (["rollout", "--episodes", "zero"], "--episodes"),
        (["rollout", "--no-such-flag"], "No such option"),
    ]:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err, (argv, err)
    assert not list(tmp_path.iterdir())
