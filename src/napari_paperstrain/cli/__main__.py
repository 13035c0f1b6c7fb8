"""``python -m napari_paperstrain.cli``: the ``paperstrain`` command."""

import sys

from napari_paperstrain.cli import main

sys.exit(main())
