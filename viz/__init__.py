"""viz: Rerun recordings and headless video of gridnav episodes.

* :mod:`viz.scene`: what is shown, computed once per episode (:func:`viz.scene.build_tracks`):
  obstacle classes, colours, grid and physics rays at every state, the agent's motion in time.
* :mod:`viz.record`: episodes to a Rerun .rrd with a default blueprint
  (:func:`viz.record.record_episodes`).
* :mod:`viz.video`: top-down and 3D frames drawn with OpenCV, encoded as H.264 mp4
  (:func:`viz.video.write_video`).
* :mod:`viz.snapshot`: a picture of a recording's contents, read back from the .rrd.

rerun, OpenCV and PyAV are imported only inside the functions that use them.
"""
