"""The napari widgets: one module per step, composed by :mod:`.analysis_widget`."""
