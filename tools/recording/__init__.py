"""MCAP recordings: the recorder (writer), the one reader, info, recover, playback on Zenoh, the Foxglove channels
and the live Foxglove bridge (view)."""
