"""The paper's mathematics and the vehicle kernels every path shares: airframe (Table 2), model (Eqs. 1/3, Table 1),
mixer (Eq. 2), frames, geodetic, the mission schedule, RK4 physics, faults, crash criteria and the world.

Beside them, the small support that every program of the project needs and that belongs to no one role: the
kernel switch and its cache (``jit``), config files and the packaged data (``config_file``, ``resources``), the
command-line parser and path checks (``cli_parser``, ``cli_paths``), the record writer and its disk-failure policy
(``storage``). numpy and numba; no sockets, no processes (docs/design.md, docs/contributing.md).
"""
