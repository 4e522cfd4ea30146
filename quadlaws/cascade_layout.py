"""Where the built-in cascades (cismc, pid, aftc) keep their numbers: the layout of their parameter vector
``prm`` and of their state ``st``, shared by their step kernels (:mod:`quadlaws.builtin_laws`) and their
hand-over hook (:mod:`quadlaws.cascade_bumpless`). A plug-in law has a layout of its own; the framework knows none
of these offsets."""

from __future__ import annotations

# Parameter vector: the cascade's options, then the gains (CISMC: 6 x (k0, k1, K, mu); PID: 6 x (kP, kI, kD)),
# then for aftc its parameter vector (quadlaws.aftc.AP_*).
(OPT_Z_FF, OPT_U1_MIN, OPT_YAW_MEASURED, OPT_COS_MIN) = range(4)
N_OPT = 4
PRM_GAINS = N_OPT
PRM_AFT = PRM_GAINS + 24
# State: integrators of the six channels (CISMC sigma, PID integral), clip counters, aftc's block.
L_SIGMA, L_INTEGRAL, L_CLIP_U1, L_CLIP_ASIN = 0, 6, 12, 13
L_AFTC = 14
N_CASCADE = L_AFTC
COUNTERS = {"u1_floor": L_CLIP_U1, "arcsin": L_CLIP_ASIN}
