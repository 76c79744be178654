csv:
  _target_: epn_lightning.loggers.CSVLogger
  save_dir: ${paths.output_dir}
  name: csv
  version: ""
