"""Recording and playback of runs as MCAP files.

- `mcap_file`: reading a recording (`open_recording`), its run information and the
  recorder's account.
- `recorder`, `recorder_node`: tripod-record, every topic of a run to an MCAP file.
- `player`, `player_node`: tripod-play, a recording published again at its pace.
"""
