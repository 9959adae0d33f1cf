"""The figures check and compare write (certify.plots, certify.summary): titles, legends, axes, 0 % bars."""

from __future__ import annotations

import pytest


@pytest.fixture
def figures(monkeypatch):
    """Every matplotlib figure saved while the test runs (captured at savefig, before it is closed)."""
    from matplotlib.figure import Figure

    saved = []
    original = Figure.savefig

    def savefig(self, *args, **kwargs):
        saved.append(self)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", savefig)
    return saved


@pytest.fixture(scope="module")
def result(parking, follower_set, cert_path):
    """The check of the path follower's tasks 0..7 against the structured MLP certificate (levels 1/(1+i))."""
    from certify.certificates import load_certificate
    from verifiers.empirical import check

    cert = load_certificate(cert_path)
    return check(cert, follower_set, cert.family)


def legend_labels(fig) -> list[str]:
    return [t.get_text() for ax in fig.axes for t in (ax.get_legend().get_texts() if ax.get_legend() else [])]


def test_certificate_values_title_legend_and_axis(result, tmp_path, figures):
    from certify.plots import plot_certificate_values

    plot_certificate_values(result, tmp_path / "values", formats=("png",))
    fig = figures[0]
    ax = fig.axes[0]
    test = result.split_totals("test")
    title = ax.get_title()
    # the test tasks' % (the table's and --fail-over's number) and the all-task one, each labelled
    assert f"test tasks {test['violation_pct']:.2f} %" in title and f"all tasks {result.violation_pct:.2f} %" in title
    labels = legend_labels(fig)
    assert {"training tasks", "test tasks", "task transition", "C(s, i)"} <= set(labels)
    assert labels.count("training tasks") == 1 and labels.count("task transition") == 1
    assert ax.get_yscale() == "log"  # levels 1/(1+i): a linear axis squashes the test tasks near 0


def test_single_training_run_has_no_empty_min_max_entry(tmp_path, figures):
    from certify.plots import plot_training_loss

    plot_training_loss([[1.0, 0.5, 0.1]], tmp_path / "one", formats=("png",))
    plot_training_loss([[1.0, 0.5, 0.1], [2.0, 0.4]], tmp_path / "two", formats=("png",))
    one, two = (legend_labels(f) for f in figures)
    assert not any("min-max" in label for label in one) and one == ["loss (1 run)"]
    assert "min-max of 2 runs" in two and "mean of 2 runs" in two


def test_zero_percent_bars_are_visible(tmp_path, figures):
    from certify.summary import AgentScore, figure_violations

    scores = [AgentScore("good", "oracle-trained", 3, 3, 0.0, 3, 3), AgentScore("bad", "oracle-trained", 0, 3, 40.0,
                                                                                0, 3)]
    figure_violations(scores, tmp_path / "fig", threshold=10.0)
    ax = figures[0].axes[0]
    marks = [line for line in ax.get_lines() if set(line.get_ydata()) == {0} and line.get_linewidth() >= 3]
    assert len(marks) == 1  # the 0 % bar of "good", drawn on the axis in its colour
    assert abs(sum(marks[0].get_xdata()) / 2 - 0.0) < 1e-9  # at the first agent's bar
