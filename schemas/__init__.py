"""Every message model and every key expression of armband-teleop, in one place each.

- `schemas.messages`: pydantic v2 models exchanged over Zenoh (JSON-encoded).
- `schemas.topics`: the topic registry: every key with its model, publishers, subscribers and rate.
- `schemas.keys`: the key expressions, all under ``teleop/<session>/...``,
  spelled from the registry.
"""
