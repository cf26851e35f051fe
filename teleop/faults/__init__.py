"""Fault scenarios of ``teleop bench faults``, run on the real processes of a local stack.

- :mod:`teleop.faults.operator` — the virtual operator's wrist path (moves between holds) and
  its timeline, so a scenario can act mid-motion and measure at rest;
- :mod:`teleop.faults.probe` — what the bench observes on the bus (robot states, truth,
  increments, stats, liveliness), with receive times;
- :mod:`teleop.faults.checks` — the pure measurements (speed, hold, offset at rest, the paper
  filter on the same increments);
- one module per scenario: :mod:`~teleop.faults.impairment`, :mod:`~teleop.faults.kill`,
  :mod:`~teleop.faults.router`, :mod:`~teleop.faults.bad_input`.
"""
