"""What ``fly --connect`` says when the record shows a flight that cannot be simulate's: a vehicle that did not start
at rest at the origin (quadftc.ground.stack_records.start_difference)."""

from types import SimpleNamespace

import numpy as np

from quadftc.ground.stack_records import start_difference


def test_a_vehicle_at_rest_at_the_origin_starts_simulates_flight():
    assert start_difference(SimpleNamespace(x=np.zeros((3, 12)))) is None


def test_a_vehicle_that_landed_elsewhere_is_said_to_start_there():
    x = np.zeros((3, 12))
    x[0, 4], x[0, 6], x[0, 8] = 8.0e-8, 2.1e-6, 6.3e-5  # psi, x, y of a landing next to the origin
    x[1, 6] = 5.0  # later rows do not matter
    why = start_difference(SimpleNamespace(x=x))
    assert why is not None
    assert why.startswith("the vehicle started at psi 8e-08, x 2.1e-06, y 6.3e-05 (m, rad, and per s), not at rest "
                          "at the origin where simulate starts")
