"""The test rig of section 2.5: reference plates, camera motion, image times, the machine.

Chessboard plates on the jaws are followed through the frames (:class:`PlateTracker`);
the fixed plate's motion is the camera's and is removed from the markers
(:func:`compensate_tracks`); the moving plate gives the jaw's travel, which synchronises
image time with the testing machine's log (:func:`find_time_shift`, Fig. 4); the log's
force then gives the ISO 1924-2 properties (:func:`tensile_properties`).
:func:`run_rig` chains them for an analysed sequence.
"""

from napari_paperstrain.engine.rig._apply import (
    RigResult,
    camera_drift,
    compensate_analysis,
    compensate_tracks,
    follow_plates,
    jaw_travel_mm,
    named_regions,
    rig_result,
    run_rig,
    sequence_times,
    with_machine_log,
)
from napari_paperstrain.engine.rig._noise import plate_noise
from napari_paperstrain.engine.rig._plates import (
    PlateTrack,
    PlateTracker,
    compensate,
    jaw_displacement_mm,
    plate_motion,
    track_plate,
    track_plates,
)
from napari_paperstrain.engine.rig._sync import (
    find_time_shift,
    force_at,
    frame_times,
    image_times,
    machine_at,
    read_image_time,
)
from napari_paperstrain.engine.rig._tensile import (
    log_tensile_properties,
    max_sliding_slope,
    strain_on_log,
    tensile_properties,
    tensile_stress_mpa,
)

__all__ = [
    "PlateTrack",
    "PlateTracker",
    "RigResult",
    "camera_drift",
    "compensate",
    "compensate_analysis",
    "compensate_tracks",
    "find_time_shift",
    "follow_plates",
    "force_at",
    "frame_times",
    "image_times",
    "jaw_displacement_mm",
    "jaw_travel_mm",
    "log_tensile_properties",
    "machine_at",
    "max_sliding_slope",
    "named_regions",
    "plate_motion",
    "plate_noise",
    "read_image_time",
    "rig_result",
    "run_rig",
    "sequence_times",
    "strain_on_log",
    "tensile_properties",
    "tensile_stress_mpa",
    "track_plate",
    "track_plates",
    "with_machine_log",
]
