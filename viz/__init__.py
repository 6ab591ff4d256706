"""viz: Rerun recordings and headless video of gridnav episodes.

* :mod:`viz.scene`: what is shown, computed once per episode (:func:`viz.scene.build_tracks`):
  obstacle classes, colours, grid and physics rays at every state, the agent's motion in time.
* :mod:`viz.record`: episodes to a Rerun .rrd with a default blueprint
  (:func:`viz.record.record_episodes`).
* :mod:`viz.video`: what a video shows (:class:`viz.video.VideoConfig`) and writing it
  (:func:`viz.video.write_video`), drawn by the renderer and encoded as H.264 mp4:

  - :mod:`viz.render`: the public renderer (:class:`viz.render.Renderer`, one frame or one
    view of a :class:`viz.render.FrameState`);
  - :mod:`viz.camera`: the 3D view's pinhole camera and the top-down mapping;
  - :mod:`viz.layers`: each episode's static layers (OpenCV), with the 3D depth map;
  - :mod:`viz.raster`: the numba kernels of the per-frame layers (lines, discs, the sphere);
  - :mod:`viz.band`: the text band;
  - :mod:`viz.encode`: PyAV's libx264, or OpenCV's mp4v writer as the fallback.
* :mod:`viz.snapshot`: a picture of a recording's contents, read back from the .rrd.

viz imports the gridnav core and :mod:`physics`; rerun, OpenCV and PyAV are imported only inside
the functions that use them.
"""
