"""Live view of a run in Foxglove (tripod-view).

- `view_node`: the node relaying the run to a Foxglove WebSocket server.
- `foxglove_relay`: the messages to Foxglove channels; `foxglove_layout`: the layout file.
"""
