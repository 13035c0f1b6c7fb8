"""Step 1 and the files: frames to grey images, the testing machine's log, result files.

Image and camera RAW files become float32 grey images in [0, 1] (:func:`read_frame`, a
lazy :class:`FrameSequence` from :func:`open_sequence`, decoded one ahead by
:func:`prefetch`); a testing machine's export becomes a :class:`MachineLog`
(:func:`read_machine_log`); an :class:`~napari_paperstrain.engine.Analysis` becomes the
files ``markers.csv``, ``strain.csv``, ``summary.json`` and ``fields.npz``
(:func:`write_results`), and is read back by :func:`read_tracking`.
"""

from napari_paperstrain.engine.io._bayer import balanced_grey, bin_bayer, mosaic_grey
from napari_paperstrain.engine.io._capture_time import READ_ERRORS, ImageTime, capture_time
from napari_paperstrain.engine.io._decode import MAX_FRAME_PIXELS, STDERR_LOCK, libraw_quiet
from napari_paperstrain.engine.io._export import (
    EXPORT_FORMATS,
    displacement_gradient,
    write_h5,
    write_vtk,
)
from napari_paperstrain.engine.io._frame_error import GREY_WEIGHTS
from napari_paperstrain.engine.io._frames import (
    IMAGE_EXTENSIONS,
    RAW_EXTENSIONS,
    FrameSequence,
    capture_order,
    list_frames,
    natural_sort_key,
    open_sequence,
    prefetch,
    read_frame,
    read_frame_list,
    sequence_route,
)
from napari_paperstrain.engine.io._machine_log import MachineLog, read_machine_log
from napari_paperstrain.engine.io._numbering import numbering_gaps
from napari_paperstrain.engine.io._results import (
    MARKER_COLUMNS,
    STRAIN_COLUMNS,
    atomic_write,
    summary,
    write_results,
)
from napari_paperstrain.engine.io._results_tracking import (
    analysis_warnings,
    break_frame,
    crowded_dots_warning,
    empty_frames_warning,
    grid_angle_warning,
    marker_flags,
    read_tracking,
    suspect_dots_warning,
    suspect_first_dots,
    tracking_summary,
)

__all__ = [
    "EXPORT_FORMATS",
    "GREY_WEIGHTS",
    "IMAGE_EXTENSIONS",
    "MARKER_COLUMNS",
    "MAX_FRAME_PIXELS",
    "RAW_EXTENSIONS",
    "READ_ERRORS",
    "STDERR_LOCK",
    "STRAIN_COLUMNS",
    "FrameSequence",
    "ImageTime",
    "MachineLog",
    "analysis_warnings",
    "atomic_write",
    "balanced_grey",
    "bin_bayer",
    "break_frame",
    "capture_order",
    "capture_time",
    "crowded_dots_warning",
    "displacement_gradient",
    "empty_frames_warning",
    "grid_angle_warning",
    "libraw_quiet",
    "list_frames",
    "marker_flags",
    "mosaic_grey",
    "natural_sort_key",
    "numbering_gaps",
    "open_sequence",
    "prefetch",
    "read_frame",
    "read_frame_list",
    "read_machine_log",
    "read_tracking",
    "sequence_route",
    "summary",
    "suspect_dots_warning",
    "suspect_first_dots",
    "tracking_summary",
    "write_h5",
    "write_results",
    "write_vtk",
]
