"""Data acquisition: the session file and the rig's devices as the real-time process sees them.

- session.py, channels.py: the HDF5 session writer, reader and crash recovery, and the datasets'
  contract (DESIGN.md).
- serial_frames.py, can_protocol.py: the sensor board's frame format and the CAN messages (DBC,
  counters, CRC); devices.py: their drivers; backend.py: board and CAN bus as one device.
- ring.py: shared-memory rings of sample blocks between the roles; queues.py: non-blocking draining.
- realtime.py: SCHED_FIFO and CPU affinity; parent.py: a role noticing its supervisor is gone.

Imports no other package of the project.
"""
