"""Viewer costs on this machine: building the scene graph, drawing a frame in viser, offscreen rendering.

    python benchmarks/viewer.py                 # appends a table to docs/benchmarks.md
    python benchmarks/viewer.py --no-browser

Scenes (synthetic files written to a temp folder with the format modules):
one G1 motion; a G1 rollout with 4 episodes and a reference robot (8 G1s);
the shipped `data/demos/box_lift.npz` with its two retargeted hand references
when present. "frame ms" is `ViewerServer.show_frame` (every moving node's
pose, inside `server.atomic()`), averaged over 100 frames, with no browser and
with one headless Chromium connected (the messages then go out over the
websocket). Playback stays real time while frame ms < 1000 / fps (33 ms at 30 fps).
"""

from __future__ import annotations

import argparse
import pathlib
import socket
import sys
import tempfile
import time

if __package__ in (None, ""):  # run as a script: make the repo root importable
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests" / "viewer"))

from benchmarks.report import append_table

REPO = pathlib.Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _frame_ms(viewer, frames: int = 100) -> float:
    t = time.perf_counter()
    for k in range(frames):
        viewer.show_frame(k % viewer.num_frames)
    return 1e3 * (time.perf_counter() - t) / frames


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--record", action="store_true", help="append the table, with the hardware, to docs/benchmarks.md (default: print only)")
    parser.add_argument("--no-browser", action="store_true", help="skip the runs with headless Chromium connected")
    parser.add_argument("--notes", default="", help="extra notes for the table")
    args = parser.parse_args()

    from viewer_files import g1_rollout, write_motion, write_rollout
    from wbm.viewer.browser import HeadlessChromium, find_chromium
    from wbm.viewer.render import OffscreenRenderer, gl_backend
    from wbm.viewer.scene_graph import build_scene_graph
    from wbm.viewer.server import ViewerServer

    tmp = pathlib.Path(tempfile.mkdtemp(prefix="wbm-viewer-bench-"))
    scenes = {
        "1 G1 motion (150 frames)": [write_motion(tmp / "wave.npz", 150)],
        "rollout, 4 episodes + reference robot (8 G1)": [write_rollout(tmp / "roll.npz", g1_rollout(4, 100))],
    }
    demo = REPO / "data" / "demos" / "box_lift.npz"
    if demo.is_file():
        scenes["box_lift demo + Sharpa and Dex3 references"] = [demo]
    browser_ok = not args.no_browser and find_chromium() is not None
    rows = []
    for name, files in scenes.items():
        t = time.perf_counter()
        graph = build_scene_graph(files)
        build_s = time.perf_counter() - t
        t = time.perf_counter()
        viewer = ViewerServer(graph, port=_free_port())
        start_s = time.perf_counter() - t
        nodes = len(viewer._batches)
        alone = _frame_ms(viewer)
        with_browser = float("nan")
        if browser_ok:
            with HeadlessChromium(800, 500) as b:
                b.navigate(viewer.url)
                deadline = time.monotonic() + 60
                while not viewer.server.get_clients() and time.monotonic() < deadline:
                    time.sleep(0.1)
                time.sleep(2.0)
                with_browser = _frame_ms(viewer)
        viewer.close()
        rows.append([name, len(graph.layers), nodes, round(build_s, 2), round(start_s, 2), alone, with_browser])

    render_rows = []
    try:
        backend = gl_backend()
        graph = build_scene_graph(scenes["1 G1 motion (150 frames)"])
        for shadows in (False, True):
            with OffscreenRenderer(graph, 640, 480, shadows=shadows) as r:
                r.render(0)
                t = time.perf_counter()
                for k in range(10):
                    r.render(k)
                render_rows.append((shadows, 1e3 * (time.perf_counter() - t) / 10))
    except Exception as e:  # no GL: report it in the notes
        backend = f"unavailable ({e})"
    notes = (
        "frame ms = `ViewerServer.show_frame` (batched meshes: one node per robot geometry and role, instance poses only), "
        "mean of 100 frames; nodes = batched mesh nodes. The G1 meshes are simplified at 3 mm (124k of 461k triangles) before "
        "they are sent. For comparison, facts/measurements.md measured `ViserUrdf.update_cfg` at ~25 ms per call for one G1. "
        f"Offscreen renderer ({backend}, 640x480, one G1): "
        + ", ".join(f"{ms:.0f} ms/frame with shadows {'on' if s else 'off'}" for s, ms in render_rows)
        + ". " + args.notes
    )
    append_table(
        "Viewer: scene graph, frame update, offscreen render",
        ["scene", "layers", "nodes", "graph build s", "server start s", "frame ms (no browser)", "frame ms (Chromium connected)"],
        rows,
        notes=notes,
        record=args.record,
    )


if __name__ == "__main__":
    main()
