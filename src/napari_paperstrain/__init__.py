"""Measure paper deformation in tensile tests from photographs of a printed dot grid.

The numerical work lives in :mod:`napari_paperstrain.engine` (numpy, scipy and
scikit-image, with rawpy, tifffile and imageio to read the files; no Qt, napari or
magicgui); the napari widgets are thin layers over it.
"""

__version__ = "0.1.0"
