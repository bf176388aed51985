"""Recording, salvage, replay and visualisation of the bus.

- `recorder.mcap_writer.McapRecordWriter`: bus bytes + schemas -> MCAP (split, flush, metadata, disk guard).
- `recorder.recorder_node.RecorderNode` / `record_main`: the recorder node (`blightscout record`).
- `recorder.recover.recover` / `recover_main`: salvage a killed recording (`blightscout recover`).
- `recorder.info.recording_info` / `info_main`: what a recording holds (`blightscout info`).
- `recorder.replay.ReplayNode` / `replay_main`: a recording back onto the bus (`blightscout replay`).
- `recorder.viewer.BlightscoutViewer`, `mcap_to_rrd`, `view_main`: the Rerun viewer (`blightscout view`).
- `recorder.mcap_reader.iter_recording`: read a recording (one file, split series, directory) in time order.

This package imports only `bus` (DESIGN.md); the viewer draws the arm from a URDF text it is given.
"""
