"""Demo statistics: events, segments, the human Ferrari–Canny epsilon, and the CLI."""

import numpy as np

from wbm.demo.contacts import contact_events
from wbm.demo.stats import demo_stats


def test_contact_events_hand_computed():
    m = np.array([0, 1, 1, 0, 0, 1, 0, 1, 1, 1], bool)
    assert contact_events(m) == [(1, 3), (5, 6), (7, 10)]
    assert contact_events(np.zeros(4, bool)) == []


def test_stats_of_shipped_demos(shipped_demos):
    s = demo_stats(shipped_demos["box_lift"])
    assert s.num_frames == 166 and abs(s.duration - 5.5) < 1e-9
    assert len(s.contact_events[0]) == 1 and len(s.contact_events[1]) == 1
    # The box is squeezed between two palms: in force closure while held, not before.
    touched = shipped_demos["box_lift"].contact_mask.any(axis=(1, 2, 3))
    assert np.mean(s.epsilon[touched, 0] > 0) > 0.8 and np.all(s.epsilon[~touched, 0] == 0)
    # One hand alone pushes the box from one side: never force closure.
    assert np.all(s.epsilon_hand[:, :, 0] == 0)
    assert abs(s.segment_durations.sum() - touched.sum() / 30.0) < 1e-9
    h = demo_stats(shipped_demos["bowl_handover"])
    assert [seg[2] for seg in h.segments] == [(-1, 0), (0, 0), (0, -1)]  # right, both, left


def test_cli_stats_prints_and_writes_png(tmp_path, capsys, monkeypatch):
    import shutil

    from tests.demo.conftest import DEMO_DIR
    from wbm.cli import main

    demo = tmp_path / "pour.npz"
    shutil.copy(DEMO_DIR / "pour.npz", demo)
    monkeypatch.chdir(tmp_path)
    main(["data", "stats", str(demo)])
    out = capsys.readouterr().out
    assert "epsilon pitcher" in out and "interaction frames" in out
    png = tmp_path / "runs" / "stats" / "pour.stats.png"  # default outputs go under runs/, not beside the demo
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
