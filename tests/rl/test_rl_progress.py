"""TrainingLogger: CSV rows, resume without duplicates, widening header, PNG output."""

import csv

from wbm.rl.progress import TrainingLogger


def _read(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_csv_rows_png_and_resume(tmp_path):
    with TrainingLogger(tmp_path, 400, plot_interval_s=1e-9, progress_bar=False) as log:
        for i in range(1, 5):
            log(i * 100, {"episode/return": float(i), "loss/value": 1.0 / i})
    rows = _read(tmp_path / "progress.csv")
    assert [r["step"] for r in rows] == ["100.0", "200.0", "300.0", "400.0"]
    assert float(rows[2]["episode/return"]) == 3.0 and float(rows[3]["loss/value"]) == 0.25
    png = (tmp_path / "curves.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp files left

    # A run resumed from the checkpoint at step 200: rows from 300 on are replaced, and a new metric widens the header.
    with TrainingLogger(tmp_path, 600, plot_interval_s=None, progress_bar=True) as log:
        log(300, {"episode/return": 30.0, "loss/value": 0.5})
        log(400, {"episode/return": 40.0, "loss/value": 0.5, "curriculum/scale": 0.1})
    rows = _read(tmp_path / "progress.csv")
    assert [float(r["step"]) for r in rows] == [100, 200, 300, 400]
    assert [float(r["episode/return"]) for r in rows] == [1.0, 2.0, 30.0, 40.0]
    assert list(rows[0]) == ["step", "curriculum/scale", "episode/return", "loss/value"]
    assert rows[0]["curriculum/scale"] == "" and float(rows[3]["curriculum/scale"]) == 0.1


def test_runs_side_by_side_draw_one_line_per_run(tmp_path, monkeypatch):
    """`plot_runs` puts every run's series into the same panel (a line each, labelled), skipping keys no run has."""
    from matplotlib.axes import Axes

    from wbm.rl.progress import plot_runs

    drawn = []
    original = Axes.plot

    def spy(self, *args, **kwargs):
        drawn.append((self.get_title(), kwargs.get("label"), list(args[1])))
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Axes, "plot", spy)
    runs = {
        "cws_s0": [{"step": 100.0, "episode/return": 1.0}, {"step": 200.0, "episode/return": 2.0}],
        "none_s0": [{"step": 100.0, "episode/return": 5.0}],
    }
    assert plot_runs(runs, ["episode/return", "missing/key"], tmp_path / "curves.png")
    assert [(label, ys) for _, label, ys in drawn] == [("cws_s0", [1.0, 2.0]), ("none_s0", [5.0])]
    assert (tmp_path / "curves.png").read_bytes()[:4] == b"\x89PNG"
