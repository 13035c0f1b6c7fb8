name: napari-paperstrain
display_name: Paper strain
# The manifest lives at the repository top level; src/napari_paperstrain/napari.yaml is a
# symlink to it so that the installed package (entry point napari_paperstrain:napari.yaml)
# finds it.
contributions:
  commands:
    - id: napari-paperstrain.get_reader
      python_name: napari_paperstrain.gui._reader:napari_get_reader
      title: Open a dot-grid frame sequence (images or camera RAW)
    - id: napari-paperstrain.demo_tensile_test
      python_name: napari_paperstrain.gui._sample_data:demo_tensile_test
      title: Load the synthetic demo tensile test
    - id: napari-paperstrain.analysis_widget
      python_name: napari_paperstrain.gui._qt.analysis_widget:PaperStrainWidget
      title: Paper strain analysis
  readers:
    - command: napari-paperstrain.get_reader
      accepts_directories: true
      filename_patterns: [
        '*.bmp', '*.BMP', '*.jpeg', '*.JPEG', '*.jpg', '*.JPG', '*.png', '*.PNG', '*.tif',
        '*.TIF', '*.tiff', '*.TIFF', '*.3fr', '*.3FR', '*.ari', '*.ARI', '*.arw', '*.ARW',
        '*.bay', '*.BAY', '*.cap', '*.CAP', '*.cr2', '*.CR2', '*.cr3', '*.CR3', '*.crw', '*.CRW',
        '*.dcr', '*.DCR', '*.dcs', '*.DCS', '*.dng', '*.DNG', '*.drf', '*.DRF', '*.erf', '*.ERF',
        '*.fff', '*.FFF', '*.iiq', '*.IIQ', '*.k25', '*.K25', '*.kdc', '*.KDC', '*.mdc', '*.MDC',
        '*.mef', '*.MEF', '*.mos', '*.MOS', '*.mrw', '*.MRW', '*.nef', '*.NEF', '*.nrw', '*.NRW',
        '*.orf', '*.ORF', '*.pef', '*.PEF', '*.ptx', '*.PTX', '*.pxn', '*.PXN', '*.raf', '*.RAF',
        '*.raw', '*.RAW', '*.rw2', '*.RW2', '*.rwl', '*.RWL', '*.rwz', '*.RWZ', '*.sr2', '*.SR2',
        '*.srf', '*.SRF', '*.srw', '*.SRW', '*.x3f', '*.X3F'
      ]
  sample_data:
    - command: napari-paperstrain.demo_tensile_test
      key: demo_tensile_test
      display_name: Demo tensile test (synthetic dot grid, 21 frames)
  widgets:
    - command: napari-paperstrain.analysis_widget
      display_name: Paper strain analysis
