"""`losses.png` of a short run shows its points (one row per stage drew a blank picture)."""

import matplotlib.pyplot as plt
from PIL import Image

from wbm.inpaint.train import loss_figure, plot_losses

ROWS = [
    {"stage": "tokenizer", "step": "4", "recon": "0.5", "ee_pos_m": "0.02", "commit": "0.1"},
    {"stage": "pose", "step": "2", "pose_ce": "3.2", "root_l1": "0.4", "duration_ce": "1.1", "pose_acc": "0.3"},
]


def test_one_point_per_stage_is_drawn(tmp_path):
    fig = loss_figure(ROWS)
    try:
        for ax in fig.axes:
            assert ax.lines, ax.get_title()
            for line in ax.lines:  # a single point is visible only as a marker
                assert len(line.get_xdata()) >= 2 or line.get_marker() not in (None, "None", "", " "), line.get_label()
    finally:
        plt.close(fig)
    csv = tmp_path / "log.csv"
    csv.write_text("stage,step,recon,ee_pos_m,commit,pose_ce,root_l1,duration_ce,pose_acc\n"
                   "tokenizer,4,0.5,0.02,0.1,,,,\npose,2,,,,3.2,0.4,1.1,0.3\n")
    assert plot_losses(csv, tmp_path / "losses.png")
    assert Image.open(tmp_path / "losses.png").size == (1100, 400)


def test_long_curves_are_lines_without_markers():
    rows = [{"stage": "tokenizer", "step": str(i), "recon": str(1.0 / (i + 1))} for i in range(50)]
    fig = loss_figure(rows)
    try:
        (line,) = fig.axes[0].lines
        assert len(line.get_xdata()) == 50 and line.get_marker() in (None, "None", "")
    finally:
        plt.close(fig)
