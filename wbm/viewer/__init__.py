"""Browser viewer (viser) and offscreen renderer (MuJoCo) of demos, motions, plans and rollouts.

* `scene_graph`: a file -> a `SceneGraph` (what to draw and where, frame by
  frame); pure numpy + MuJoCo kinematics, no browser, no GL.
* `server`: serves a `SceneGraph` with viser (timeline, play/pause, metrics).
* `render`: draws a `SceneGraph` with MuJoCo's offscreen renderer (PNG, GIF, MP4).
* `browser`: a minimal headless-Chromium DevTools client (screenshots of the page).
"""
