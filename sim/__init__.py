"""The simulated world: the person and the devices (virtual operator, sensor and Bluetooth link
models, EMG synthesis, paths and scripts, the task operator, the haptic stylus).

The world and the estimator are strangers: ``sim`` imports only ``common`` and ``schemas``, and no
service imports ``sim`` (``tests/unit/test_architecture.py`` checks both on the import graph). The
world runs as a process of its own, ``python -m sim`` (``teleop sim``), which streams its
simulated devices onto the bus in the ingest's place: the same loop (``common.device_node``),
the same keys and the same service name (``ingest``: the bands' publisher that status, the ACL
policy and the fault bench know), so a stack is the same with real or simulated bands.

Playing the hardware: ``python -m sim --bands-listen tcp/127.0.0.1:PORT`` (``sim.bands``) dresses
the operator in two simulated Myo bands that speak the Myo GATT protocol over a local radio in
Bluetooth's place (``sim.band_radio``, ``sim.myo_band``); the ingest reads them with the real
bands' driver (``--source myo --radio tcp/...``), stamping arrival times itself, and this process
then publishes only the ground truth and the script's commands (as the service ``sim``). Without
``--bands-listen`` the simulated bands hand the bus host arrival stamps, not their sampling
instants (``sim.virtual``).
"""
