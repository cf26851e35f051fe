"""Input devices of the ingest service: one file per device, all behind devices.base.Device."""
