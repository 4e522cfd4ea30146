import os

# MAVLink 2 everywhere (pymavlink defaults to MAVLink 1 unless told before its first import).
os.environ.setdefault("MAVLINK20", "1")
# Every sitl_plant a test starts runs lockstep as fast as the companion answers (alone it paces at real time).
os.environ["PX4_SIM_SPEED_FACTOR"] = "0"

# The tiers: tests marked by the fixtures that start processes, and every test checked for the processes it starts
# (a plugin, so that it covers examples/laws/tests as well).
pytest_plugins = ["support.tiers", "pytester"]  # pytester: tests/test_tiers.py runs pytest on a test file
