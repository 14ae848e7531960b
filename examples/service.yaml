# bodyfuse service config: `bodyfuse serve --config examples/service.yaml`.
# Every field is optional (`bodyfuse config --print-default` prints the defaults); unknown fields
# are an error. Paths are relative to the working directory.

# Where frame sets come from: a recording, once or looped...
source:
  kind: recording
  path: examples/sample
  loop: true
# ...or a folder that a capture program writes frame sets into (recording layout); frame set k is
# taken once every camera's colour and depth image of k exist and have not changed for settle_s.
# source:
#   kind: folder
#   path: /data/live
#   poll_interval_s: 0.1
#   settle_s: 0.2

# Recordings: take frame sets at the recording's rate, dropping (and counting) what the stages miss.
realtime: true
parser: bodypix        # bodypix | masks | <parser spec.yaml>
detector: null         # yolox | gt | <detector spec.yaml>; default as `run`
pipeline_config: null  # examples/run.yaml format
model: null            # body model npz; default models/anny/anny.npz
fit_config: null       # examples/fit.yaml format
no_fit: false
out: out/service       # report.json, report.jsonl (and frames/ with write_frames)
write_frames: false
viewer:
  spawn: false         # start a viewer
  connect: null        # stream to a running viewer: rerun+http://127.0.0.1:9876/proxy
  serve: 127.0.0.1:9876  # host the gRPC endpoint; viewers join with `rerun --connect rerun+http://127.0.0.1:9876/proxy`
  save: null           # also save the stream to an .rrd
ort_library: null
