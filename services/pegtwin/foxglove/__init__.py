"""The twin as a Foxglove source: recordings that open in Foxglove's 3D panel and a live WebSocket endpoint."""
