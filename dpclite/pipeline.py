"""The course's pipeline in one figure: the paper's figure 1 (system overview) in the course's terms.

:data:`STAGES` lists, in order, what each stage makes, the equations it uses, the package module that
computes it and the chapters that teach it; :func:`pipeline_figure` draws them as a chain of boxes, with
the blind corrections (which see no image) as a branch beside the network.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Stage:
    """One box of the pipeline: its name, what it makes, the package module and the chapters."""

    name: str
    makes: str
    module: str
    chapters: tuple[int, ...]


STAGES = (
    Stage("stereo images", "rectified pairs:\nKITTI or\nthe course's world", "dpclite.datasets.kitti", (3, 4, 6)),
    Stage("S-VO", "motion $\\hat T_{i,i+1}$\n(eqs. 26-28)", "dpclite.odometry.vo", (5,)),
    Stage("windows", "$\\hat T_{i,i+\\Delta p}$ and\nthe images at\nboth ends", "dpclite.learning.dataset", (7,)),
    Stage("targets", "$T^*_i$ (eq. 1),\n$\\Sigma$ (eqs. 5-6)", "dpclite.learning.targets", (2, 7)),
    Stage("DPC-Net", "$\\xi$ from the images\n(fig. 2), loss\n(eqs. 2-3, 14)", "dpclite.learning.dpcnet", (2, 7)),
    Stage("pose graph", "VO and corrections\nfused (eqs. 21-25,\nfig. 3)", "dpclite.fusion.posegraph", (8,)),
    Stage("metrics", "m-ATE, c-ATE,\nsegment errors\n(eqs. 30-32)", "dpclite.evaluation.metrics", (3, 9)),
)

#: The branch that sees no image: fitted on the same windows and targets, fused the same way.
BLIND = Stage("blind corrections", "constant, or linear\nin $\\hat\\xi$: no image", "dpclite.learning.baselines", (6, 7))


def pipeline_figure(stages: tuple[Stage, ...] = STAGES, blind: Stage | None = BLIND):
    """The pipeline as a left-to-right chain of boxes (name, what it makes, chapters), with ``blind``
    drawn under the network, from the targets to the pose graph. Returns the matplotlib figure."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyBboxPatch

    width, height, gap = 1.25, 0.95, 0.3
    fig, ax = plt.subplots(figsize=(1.6 * len(stages) + 0.4, 3.6))
    ax.set_xlim(-0.1, len(stages) * (width + gap) - gap + 0.1)
    ax.set_ylim(-1.4, 1.1)
    ax.axis("off")

    def box(x, y, stage, colour):
        ax.add_patch(FancyBboxPatch((x, y), width, height, boxstyle="round,pad=0.02", fc=colour, ec="0.3"))
        chapters = ", ".join(map(str, stage.chapters))
        ax.text(x + width / 2, y + height - 0.13, stage.name, ha="center", va="center", weight="bold", fontsize=8.5)
        ax.text(x + width / 2, y + height / 2 - 0.07, stage.makes, ha="center", va="center", fontsize=7.5)
        ax.text(x + width / 2, y + 0.08, f"ch. {chapters}", ha="center", va="center", fontsize=7, color="0.35")

    def arrow(x0, y0, x1, y1):
        ax.annotate("", xy=(x1, y1), xytext=(x0, y0), arrowprops=dict(arrowstyle="->", color="0.3"))

    x = [k * (width + gap) for k in range(len(stages))]
    for k, stage in enumerate(stages):
        box(x[k], 0.0, stage, "#cfe2f3" if stage.name == "DPC-Net" else "0.92")
        if k:
            arrow(x[k - 1] + width, height / 2, x[k], height / 2)
    names = [s.name for s in stages]
    if blind is not None and "DPC-Net" in names and "pose graph" in names:
        k = names.index("DPC-Net")
        box(x[k], -1.3, blind, "0.97")
        arrow(x[k - 1] + width / 2, 0.0, x[k], -1.3 + height / 2)
        arrow(x[k] + width, -1.3 + height / 2, x[k + 1] + width / 2, 0.0)
    ax.set_title("The pipeline (the paper's figure 1 in the course's terms)", fontsize=10)
    return fig
