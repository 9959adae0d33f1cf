"""The comparison figure of the paper (Figure 2) and a Markdown summary that embeds the pictures.

Figure 2: violation % per agent on the test tasks, one bar per certificate
(e.g. oracle-trained and RL-trained), each bar labelled with the test tasks passed
out of those checked and the %, and a star on an agent that did not solve all of
its training tasks (its certificate could not be trained on solving trajectories,
or the agent failed the tasks it was trained on). A 0 % bar has no height: it is
drawn as a thick line on the axis in its colour, so that it is seen to be there.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from certify.files import atomic_path


@dataclass(frozen=True)
class AgentScore:
    """One bar of Figure 2: an agent checked against one certificate on the test tasks."""

    agent: str
    certificate: str
    passed: int
    tasks: int
    violation_pct: float
    solved: int
    trajectories: int
    solved_all_training: bool | None = True
    """None: the agent was not rolled out on the training tasks (no star, "n/a")."""


def training_label(solved_all: bool | None, no: str = "no *") -> str:
    """How tables show whether the agent solved all its training tasks."""
    return "n/a" if solved_all is None else ("yes" if solved_all else no)


def figure_violations(scores: Sequence[AgentScore], out_stem: str | os.PathLike, threshold: float,
                      title: str = "certificate violations on the test tasks") -> list[Path]:
    """Draw Figure 2 and write ``out_stem.png`` and ``out_stem.svg`` atomically; returns both paths."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    agents = list(dict.fromkeys(s.agent for s in scores))
    certs = list(dict.fromkeys(s.certificate for s in scores))
    by_key = {(s.agent, s.certificate): s for s in scores}
    width = 0.8 / max(len(certs), 1)
    fig = Figure(figsize=(max(5.0, 1.6 * len(agents) + 1.5), 4.0), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    colors = ["tab:blue", "tab:orange", "tab:green", "tab:purple"]
    for c, cert in enumerate(certs):
        labelled = False  # one legend entry per certificate, on its first bar (the first agent may lack it)
        for a, agent in enumerate(agents):
            s = by_key.get((agent, cert))
            if s is None:
                continue
            x = a + (c - (len(certs) - 1) / 2) * width
            color = colors[c % len(colors)]
            ax.bar(x, s.violation_pct, width=width * 0.95, color=color, label=None if labelled else cert)
            if s.violation_pct == 0:  # a bar of height 0 is invisible: mark where it stands
                ax.plot([x - width * 0.45, x + width * 0.45], [0, 0], color=color, lw=4, solid_capstyle="butt",
                        clip_on=False, zorder=3)
            labelled = True
            star = "*" if s.solved_all_training is False else ""
            ax.text(x, s.violation_pct + 1.0, f"{s.passed}/{s.tasks}{star}\n{s.violation_pct:.2f}%",
                    ha="center", va="bottom", fontsize=7)
    ax.axhline(threshold, color="0.4", ls=":", lw=1, label=f"pass threshold {threshold:g}%")
    ax.set_xticks(range(len(agents)), agents, rotation=15)
    ax.set_ylabel("violation % (test tasks)")
    ax.set_ylim(0, max([s.violation_pct for s in scores] + [threshold]) * 1.25 + 5)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    paths = []
    for ext in ("png", "svg"):
        path = Path(f"{out_stem}.{ext}")
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=ext)
        paths.append(path)
    return paths


def write_summary(path: str | os.PathLike, title: str, scores: Sequence[AgentScore], threshold: float,
                  images: Sequence[str | os.PathLike] = (), notes: Sequence[str] = ()) -> Path:
    """A short Markdown summary: the table of scores, then the pictures (paths relative to ``path``)."""
    path = Path(path)
    lines = [f"# {title}", "", f"A test task passes when its violation % is at most {threshold:g} %.", "",
             "| agent | certificate | test tasks passed | test trajectories solved | violation % "
             "| solved all training tasks |",
             "|---|---|---|---|---|---|"]
    for s in scores:
        lines.append(f"| {s.agent} | {s.certificate} | {s.passed}/{s.tasks} | {s.solved}/{s.trajectories} | "
                     f"{s.violation_pct:.2f} | {training_label(s.solved_all_training, 'no (*)')} |")
    lines.append("")
    lines.extend(notes)
    if notes:
        lines.append("")
    for img in images:
        rel = os.path.relpath(Path(img), path.parent)
        lines.extend([f"![{Path(img).stem}]({rel})", ""])
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines))
    return path
