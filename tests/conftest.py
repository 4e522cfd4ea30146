import os

# MAVLink 2 everywhere (pymavlink defaults to MAVLink 1 unless told before its first import).
os.environ.setdefault("MAVLINK20", "1")
