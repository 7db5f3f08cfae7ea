"""Tests of dpclite.pipeline: every stage names a real module and real chapters, in the pipeline's order."""

from __future__ import annotations

import importlib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

from dpclite.pipeline import BLIND, STAGES, pipeline_figure  # noqa: E402

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


def test_every_stage_names_an_importable_module_and_existing_chapters():
    for stage in STAGES + (BLIND,):
        importlib.import_module(stage.module)
        for chapter in stage.chapters:
            assert list(NOTEBOOKS.glob(f"{chapter:02d}_*.ipynb")), (stage.name, chapter)


def test_the_chain_runs_from_images_to_metrics_through_the_network_and_the_pose_graph():
    names = [s.name for s in STAGES]
    assert names[0] == "stereo images" and names[-1] == "metrics"
    assert names.index("S-VO") < names.index("targets") < names.index("DPC-Net") < names.index("pose graph")


def test_figure_draws_one_box_per_stage_and_the_blind_branch():
    import matplotlib.pyplot as plt

    fig = pipeline_figure()
    texts = {t.get_text() for t in fig.axes[0].texts}
    assert {s.name for s in STAGES + (BLIND,)} <= texts
    assert len(fig.axes[0].patches) == len(STAGES) + 1
    plt.close(fig)
    fig = pipeline_figure(blind=None)
    assert len(fig.axes[0].patches) == len(STAGES)
    plt.close(fig)
