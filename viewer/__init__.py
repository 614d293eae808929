"""Reading sessions back: gains, reports and (later) the live Rerun dashboard. May import `daq`."""
