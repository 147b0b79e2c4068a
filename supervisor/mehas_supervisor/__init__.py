"""mehas supervisor: design gains, set them over CAN, run synchronized experiments, log, plot,
report. The CAN protocol is firmware/proto/mehas.dbc (docs/protocol.md)."""

__version__ = "0.3.0"
