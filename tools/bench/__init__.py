"""Speed on this machine: ticks per second in-process and over Zenoh (scaling), the bare Zenoh lockstep floor
(zenoh_floor), and the reference fingerprints that show a change moved no result (fingerprint)."""
