"""`wbm view` (heavy imports stay inside `run`)."""

from __future__ import annotations

import dataclasses
import math
import pathlib

import tyro

from wbm.errors import UsageError
from wbm.terminal import count

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


@dataclasses.dataclass(frozen=True)
class View:
    """Show demo, motion, plan and rollout files in the browser (viser), or render them to a file.

    Several files (and the episodes of a rollout) stand side by side along y.
    """

    files: tyro.conf.Positional[tuple[pathlib.Path, ...]]
    """demo, hand reference, motion, plan or rollout .npz files (told apart by their format field), or G1 motion CSVs
    in the LAFAN1 or BONES-SEED layout."""
    port: int = 8080
    """Port of the viewer (the next free one if taken)."""
    host: str = "127.0.0.1"
    """Address to listen on; anything but localhost exposes the viewer to the network."""
    spacing: float = 1.5
    """Metres between files (and rollout episodes) along y."""
    mesh_cell: float = 0.003
    """Robot meshes are simplified on a grid of this size (m) before drawing; 0 draws the full URDF meshes."""
    hand_refs: bool = True
    """Also show the retargeted hand references found beside a demo (`<demo>.sharpa_ref.npz`, `<demo>.dex3_ref.npz`)."""
    record: pathlib.Path | None = None
    """Render the whole timeline to this .gif (needs nothing more) or .mp4 (needs an ffmpeg executable) with MuJoCo's
    offscreen renderer (no browser)."""
    screenshot: pathlib.Path | None = None
    """Render one frame to this .png with MuJoCo's offscreen renderer (no browser)."""
    frame: int = 0
    """Timeline frame of --screenshot and --browser-screenshot."""
    width: int = 960
    """Image width of --record / --screenshot / --browser-screenshot (pixels)."""
    height: int = 600
    """Image height of --record / --screenshot / --browser-screenshot (pixels)."""
    fps: float | None = None
    """Frame rate of --record (default: the timeline's, at most 30 for GIFs)."""
    camera: tuple[float, float, float, float, float, float] | None = None
    """Camera of --record / --screenshot: `X Y Z DISTANCE AZIMUTH ELEVATION` (the point looked at in the viewer's
    world, m; distance m; azimuth and elevation deg, MuJoCo's free camera): one view of every layer, each labelled
    above it. Default: a tile per layer (file or episode), seen from the front and framed on its robots, hands and
    objects, all at one scale, its label in the corner."""
    zoom: float | None = None
    """Divide the camera distance of --record / --screenshot by this (> 1: closer; default 1)."""
    labels: bool = True
    """Draw each layer's number and file name (and episode) into --record / --screenshot."""
    browser_screenshot: pathlib.Path | None = None
    """Serve, open the page in headless Chromium, and save what the browser shows at --frame to this .png (then exit)."""

    def run(self) -> None:
        from rich.console import Console

        from wbm.fileio import check_output_file
        from wbm.viewer.scene_graph import build_scene_graph

        console = Console(stderr=True, soft_wrap=True)
        outputs = [p for p in (self.record, self.screenshot, self.browser_screenshot) if p is not None]
        if len(outputs) > 1:
            raise UsageError("give one of --record, --screenshot and --browser-screenshot")
        offscreen = self.record is not None or self.screenshot is not None
        given = {"--camera": self.camera is not None, "--zoom": self.zoom is not None, "--no-labels": not self.labels}
        for flag in (f for f, on in given.items() if on):
            if not offscreen:
                raise UsageError(f"{flag} is an option of --record and --screenshot; give one of them")
        if self.camera is not None and not self.camera[3] > 0.0:
            raise UsageError(f"--camera: DISTANCE is {self.camera[3]}; expected > 0 (m)")
        if self.zoom is not None and not (math.isfinite(self.zoom) and self.zoom > 0.0):
            raise UsageError(f"--zoom {self.zoom}: expected a number > 0 (> 1 moves the camera closer)")
        # The outputs before the files load: a wrong extension or an unwritable folder costs nothing.
        if self.screenshot is not None:
            check_output_file(self.screenshot, (".png",), "--screenshot")
        if self.record is not None:
            check_output_file(self.record, (".gif", ".mp4"), "--record")
        if self.browser_screenshot is not None:
            from wbm.viewer.browser import require_chromium

            check_output_file(self.browser_screenshot, (".png",), "--browser-screenshot")
            require_chromium()  # before the files load and the server starts
        graph = build_scene_graph(self.files, spacing=self.spacing, hand_refs=self.hand_refs)
        if not 0 <= self.frame < graph.num_frames:
            raise UsageError(f"--frame {self.frame}: the timeline has frames 0 to {graph.num_frames - 1}")
        for i, layer in enumerate(graph.layers):
            console.print(f"layer {i}: {layer.label} ({layer.kind}, {count(layer.num_frames, 'frame')} at {layer.fps:g} fps)")
            for why in layer.info.get("skipped hand references", ()):
                console.print(f"[yellow]warning: skipped a hand reference: {why}[/yellow]")
        if self.record is not None or self.screenshot is not None:
            self._render(graph, console)
            return
        if self.browser_screenshot is not None:
            self._browser_screenshot(graph, console)
            return
        from wbm.viewer.server import serve

        if self.host not in LOCAL_HOSTS:
            console.print(
                f"[yellow]warning: listening on {self.host}: anyone who can reach this machine on port {self.port} "
                "can see the viewer (it has no authentication)[/yellow]"
            )
        serve(graph, host=self.host, port=self.port, mesh_cell=self.mesh_cell, verbose=self._debug)

    @property
    def _debug(self) -> bool:
        """`--debug` was given (the `debug` field `wbm.cli` adds to every command; absent when built in code)."""
        return bool(getattr(self, "debug", False))

    def _browser_screenshot(self, graph, console) -> None:
        from wbm.viewer.browser import save_browser_screenshot
        from wbm.viewer.server import ViewerServer

        viewer = ViewerServer(graph, host="127.0.0.1", port=self.port, mesh_cell=self.mesh_cell, verbose=self._debug)
        try:
            path = save_browser_screenshot(viewer, self.browser_screenshot, frame=self.frame, width=self.width, height=self.height)
        finally:
            viewer.close()
        console.print(f"wrote {path}")

    def _camera(self):
        """`OffscreenRenderer`'s camera `(lookat (3,), distance, azimuth, elevation)` from --camera, or None."""
        if self.camera is None:
            return None
        import numpy as np

        x, y, z, dist, az, el = self.camera
        return np.array([x, y, z]), float(dist), float(az), float(el)

    def _render(self, graph, console) -> None:
        from wbm.viewer.render import gl_backend, record, save_screenshot

        console.print(f"offscreen GL backend: {gl_backend()}")
        if self.screenshot is not None:
            path = save_screenshot(
                graph, self.screenshot, frame=self.frame, width=self.width, height=self.height, mesh_cell=self.mesh_cell,
                camera=self._camera(), zoom=self.zoom or 1.0, labels=self.labels,
            )
            console.print(f"wrote {path}")
        if self.record is not None:
            from rich.progress import Progress

            with Progress(console=console, transient=True, disable=not console.is_terminal) as bar:
                task = bar.add_task("rendering", total=None)
                path = record(
                    graph,
                    self.record,
                    width=self.width,
                    height=self.height,
                    fps=self.fps,
                    mesh_cell=self.mesh_cell,
                    progress=lambda done, total: bar.update(task, completed=done, total=total),
                    camera=self._camera(),
                    zoom=self.zoom or 1.0,
                    labels=self.labels,
                )
            console.print(f"wrote {path}")
