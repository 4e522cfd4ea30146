"""Laws from a file that is not installed (--controller tests/law_files/my_laws.py:OBJECT), for tests/test_laws.py.

Two laws with the same arithmetic (only + - * /, so numba and Python round alike): a compiled kernel and a plain
Python class, a small-angle PD cascade valid at the square's zero yaw; and a law that outputs motor w^2.
"""

from dataclasses import dataclass, field

import numpy as np

from quadlaws.law import Law
from quadrotor.jit import kernel


@dataclass(frozen=True)
class Gains:
    kp: float = field(default=2.0, metadata={"allowed": (0.0, 10.0)})
    kd: float = 2.8
    katt: float = 100.0
    datt: float = 20.0
    mode: str = field(default="plain", metadata={"allowed": ("plain", "other")})


def pack(g, ctx):
    af = ctx.airframe
    return np.array([g.kp, g.kd, g.katt, g.datt, af.m, af.g, af.Ix, af.Iy, af.Iz])


@kernel
def step(t, x, ref, prm, p, dt, esc, w2, st, u, att):
    ax = ref[6] + prm[0] * (ref[0] - x[6]) + prm[1] * (ref[3] - x[7])
    ay = ref[7] + prm[0] * (ref[1] - x[8]) + prm[1] * (ref[4] - x[9])
    az = ref[8] + prm[0] * (ref[2] - x[10]) + prm[1] * (ref[5] - x[11])
    u[0] = prm[4] * (prm[5] + az)
    att[0] = -ay / prm[5]
    att[1] = ax / prm[5]
    u[1] = prm[6] * (prm[2] * (att[0] - x[0]) - prm[3] * x[1])
    u[2] = prm[7] * (prm[2] * (att[1] - x[2]) - prm[3] * x[3])
    u[3] = prm[8] * (prm[2] * (ref[9] - x[4]) - prm[3] * x[5])
    st[0] += 1.0


@kernel
def allocating_step(t, x, ref, prm, p, dt, esc, w2, st, u, att):
    """:func:`step` through an array it allocates each period, as a law's author may well write it."""
    v = np.empty(4)
    step(t, x, ref, prm, p, dt, esc, w2, st, v, att)
    u[:] = v


class PyPd:
    """The same law as a plain Python class."""

    gains = Gains

    def __init__(self, gains, airframe, dt):
        self.prm = pack(gains, type("Ctx", (), {"airframe": airframe})())
        self.u = np.zeros(4)

    def reset(self):
        pass

    def update(self, t, x, ref):
        prm, u = self.prm, self.u
        ax = ref[6] + prm[0] * (ref[0] - x[6]) + prm[1] * (ref[3] - x[7])
        ay = ref[7] + prm[0] * (ref[1] - x[8]) + prm[1] * (ref[4] - x[9])
        az = ref[8] + prm[0] * (ref[2] - x[10]) + prm[1] * (ref[5] - x[11])
        u[0] = prm[4] * (prm[5] + az)
        phi_d, theta_d = -ay / prm[5], ax / prm[5]
        self.attitude_reference = (phi_d, theta_d)
        u[1] = prm[6] * (prm[2] * (phi_d - x[0]) - prm[3] * x[1])
        u[2] = prm[7] * (prm[2] * (theta_d - x[2]) - prm[3] * x[3])
        u[3] = prm[8] * (prm[2] * (ref[9] - x[4]) - prm[3] * x[5])
        return u


class PyPdBumpless(PyPd):
    """PyPd with a bumpless hook: at a hand-over its first command is the filter state it is told, the difference
    kept on as an offset, as a law with integrators would set them. It logs its calls for the test."""

    def __init__(self, gains, airframe, dt):
        super().__init__(gains, airframe, dt)
        self.offset = np.zeros(4)
        self.target = None
        self.calls = []

    def reset(self):
        self.offset[:] = 0.0
        self.target = None
        self.calls.append(("reset",))

    def bumpless(self, t, x, u_sat):
        self.target = u_sat.copy()  # the reference is not known until the next update: the offset is set there
        self.calls.append(("bumpless", t, x.copy(), u_sat.copy()))

    def update(self, t, x, ref):
        u = super().update(t, x, ref)
        if self.target is not None:
            self.offset[:] = self.target - u
            self.target = None
        u += self.offset
        return u


class Hover:
    """Motor w^2 directly: every motor at the hover speed of the nominal airframe."""

    output = "w2"

    def __init__(self, gains, airframe, dt):
        self.w2 = np.full(4, airframe.m * airframe.g / (4.0 * airframe.b))

    def reset(self):
        pass

    def update(self, t, x, ref):
        return self.w2


COMPILED = Law(name="compiled-pd", gains=Gains, n_state=1, step=step, pack=pack)
ALLOCATING = Law(name="allocating-pd", gains=Gains, n_state=1, step=allocating_step, pack=pack)
