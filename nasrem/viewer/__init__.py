"""The live Rerun view of a run and its lossless recording (issue 6).

- :mod:`nasrem.viewer.rerun_mode`: ``--rerun off|spawn|save[:PATH]|serve`` (:func:`parse_rerun_option`),
  the default for headless machines, and opening the stream with a per-run recording id,
- :mod:`nasrem.viewer.recorder`: :class:`Recorder`, which logs blocks of ring samples and record
  snapshots with Rerun's columnar API on the ``servo_cycle``, ``sim_time`` and ``wall_time`` timelines,
- :mod:`nasrem.viewer.viewer_node`: :class:`ViewerNode`, the viewer process (outside the servo chain),
  and :func:`viewer_node_spec` to add it to a run,
- :mod:`nasrem.viewer.blueprint`: the default layout and the entity paths,
- :mod:`nasrem.viewer.screenshot`: a picture of the web viewer in headless Chromium (docs).
"""

from __future__ import annotations

from nasrem.viewer.rerun_mode import (
    APPLICATION_ID,
    RerunMode,
    default_rerun_mode,
    has_display,
    open_recording_stream,
    parse_rerun_option,
)

__all__ = [
    "APPLICATION_ID",
    "RerunMode",
    "default_rerun_mode",
    "has_display",
    "open_recording_stream",
    "parse_rerun_option",
]
