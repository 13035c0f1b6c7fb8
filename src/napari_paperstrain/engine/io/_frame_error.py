"""What every frame reader shares: the extensions, the grey weights and the one-line
:class:`FrameError`."""

from __future__ import annotations

from pathlib import Path

from napari_paperstrain.engine._errors import FrameError

__all__ = ["GREY_WEIGHTS", "IMAGE_EXTENSIONS", "RAW_EXTENSIONS"]

RAW_EXTENSIONS = frozenset(
    ".3fr .ari .arw .bay .cap .cr2 .cr3 .crw .dcr .dcs .dng .drf .erf .fff .iiq .k25 .kdc .mdc "
    ".mef .mos .mrw .nef .nrw .orf .pef .ptx .pxn .raf .raw .rw2 .rwl .rwz .sr2 .srf .srw "
    ".x3f".split()
)
IMAGE_EXTENSIONS = frozenset({".tif", ".tiff", ".png", ".jpg", ".jpeg", ".bmp"})

#: R, G, B weights of a grey level (Rec. 709 luminance), for every RAW route.
GREY_WEIGHTS: tuple[float, float, float] = (0.2126, 0.7152, 0.0722)  # R, G, B (Rec. 709)


def frame_error(path: Path, text: str) -> FrameError:
    return FrameError(f"{path.name}: {text}", path)
