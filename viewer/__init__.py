"""Seeing sessions, live and afterwards.

- dashboard.py, ring_consumer.py: the live Rerun dashboard (the viewer role reads the rings);
  web_viewer.py, web_guard.py: `--viewer serve` on 127.0.0.1; rrd_file.py: compacting recordings.
- replay.py: a session file as a Rerun recording; report.py, plots.py, gains.py, iso2631.py: figures,
  lock-in gains and comfort metrics for `rig report`.

May import `daq`.
"""
