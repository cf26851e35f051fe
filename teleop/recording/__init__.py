"""Record every message of a session to MCAP, and replay it with the original timing.

The MCAP file holds one channel per key (topic = the key expression, message encoding ``json``,
schema = the message's JSON Schema), log time = receive time, publish time = the sender's
``publish_ts_ns``. Payloads are stored as received, so a replay puts exactly the same bytes on
the bus: any single service can then be run in isolation on recorded input. Foxglove and the
``mcap`` CLI open these files too.

Modules: ``record`` (the recorder), ``read`` (the reader), ``replay`` (timing and retargeting),
``compare`` (replaying into a fresh sync and robot, and comparing the robot's paths).
"""
