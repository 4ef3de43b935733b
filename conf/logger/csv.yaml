csv:
  # keeps metrics.csv across a resume (Lightning's CSVLogger deletes it): utils/loggers.py
  _target_: normalstitch.utils.loggers.ResumableCSVLogger
  save_dir: ${paths.output_dir}
  name: csv
  version: ""
