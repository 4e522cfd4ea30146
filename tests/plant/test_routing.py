"""The plant's MAVLink router (sitl_plant/routing.py) against the rules of https://mavlink.io/en/guide/routing.html:
broadcasts everywhere but back, addressed messages only where the addressee was heard, ours to nobody."""

from __future__ import annotations

from sitl_plant.routing import MAX_HOPS, MAX_ROUTES, Router

COMP, GCS, LISTEN = "companion", "gcs", "gcs-listen"
LINKS = [COMP, GCS, LISTEN]
A_COMP, A_QGC, A_MAVPROXY, A_GCS = ("127.0.0.1", 14540), ("10.0.0.2", 40001), ("10.0.0.3", 40002), ("127.0.0.1", 14550)


def _router() -> Router:
    r = Router(sysid=1, compid=1)
    r.learn(COMP, A_COMP, 1, 191)  # the companion, our system
    r.learn(GCS, A_GCS, 255, 190)  # the ground station on --gcs
    r.learn(LISTEN, A_QGC, 254, 190)  # two ground stations on the listening port
    r.learn(LISTEN, A_MAVPROXY, 253, 190)
    return r


def test_a_broadcast_goes_to_every_other_link_and_all_its_peers_never_back():
    r = _router()
    assert r.hops(COMP, "HEARTBEAT", (1, 191), 0, 0, LINKS) == [(GCS, None), (LISTEN, None)]
    assert r.hops(GCS, "HEARTBEAT", (255, 190), 0, 0, LINKS) == [(COMP, None), (LISTEN, None)]
    # a broadcast from a sender never heard before is still a broadcast
    assert r.hops(LISTEN, "STATUSTEXT", (7, 1), 0, 0, LINKS) == [(COMP, None), (GCS, None)]


def test_a_message_for_this_autopilot_is_ours_alone():
    r = _router()
    assert r.hops(GCS, "COMMAND_LONG", (255, 190), 1, 1, LINKS) == []
    assert r.hops(COMP, "MISSION_REQUEST_LIST", (1, 191), 1, 1, LINKS) == []


def test_an_addressed_message_goes_only_to_the_link_and_peer_where_its_addressee_was_heard():
    r = _router()
    assert r.hops(GCS, "COMMAND_LONG", (255, 190), 1, 191, LINKS) == [(COMP, A_COMP)]
    assert r.hops(COMP, "COMMAND_ACK", (1, 191), 254, 190, LINKS) == [(LISTEN, A_QGC)]  # not to MAVProxy beside it
    assert r.hops(COMP, "COMMAND_ACK", (1, 191), 255, 190, LINKS) == [(GCS, A_GCS)]


def test_unknown_addressees_and_the_incoming_link_get_nothing():
    r = _router()
    assert r.hops(GCS, "COMMAND_LONG", (255, 190), 1, 100, LINKS) == []  # camera 100 never heard
    assert r.hops(GCS, "COMMAND_LONG", (255, 190), 42, 1, LINKS) == []  # system 42 never heard
    assert r.hops(LISTEN, "COMMAND_LONG", (254, 190), 253, 190, LINKS) == []  # MAVProxy is on the incoming link


def test_a_message_for_a_whole_system_goes_where_any_of_its_components_was_heard():
    r = _router()
    r.learn(COMP, A_COMP, 1, 100)  # a camera behind the companion
    assert r.hops(GCS, "COMMAND_LONG", (255, 190), 1, 0, LINKS) == [(COMP, A_COMP)]  # once, not once a component
    assert r.hops(COMP, "PARAM_REQUEST_LIST", (1, 191), 254, 0, LINKS) == [(LISTEN, A_QGC)]


def test_a_component_heard_in_two_places_is_sent_to_both():
    r = _router()
    r.learn(GCS, A_GCS, 1, 191)  # the same companion id also on the ground link (a second route)
    assert r.hops(LISTEN, "COMMAND_LONG", (254, 190), 1, 191, LINKS) == [(COMP, A_COMP), (GCS, A_GCS)]


def test_the_actuator_input_and_our_own_id_are_never_forwarded_nor_learnt():
    r = _router()
    assert r.hops(COMP, "HIL_ACTUATOR_CONTROLS", (1, 191), 0, 0, LINKS) == []
    r.learn(GCS, A_GCS, 1, 1)  # somebody using our id (or our own frame come back): no route to ourselves
    r.learn(GCS, A_GCS, 9, 0)  # component 0 is nobody's address
    assert (1, 1) not in r.routes and (9, 0) not in r.routes
    assert r.hops(GCS, "HEARTBEAT", (1, 1), 0, 0, LINKS) == []


def test_the_table_is_bounded_and_forgets_the_longest_silent_first():
    r = Router(sysid=1, compid=1)
    r.learn(COMP, A_COMP, 1, 191)
    for i in range(MAX_ROUTES + 10):
        r.learn(GCS, A_GCS, 2, 1 + i)
        r.learn(COMP, A_COMP, 1, 191)  # the companion keeps talking
    assert len(r.routes) == MAX_ROUTES
    assert (1, 191) in r.routes and (2, 1) not in r.routes and (2, MAX_ROUTES + 10) in r.routes
    # one component in many places (a ground station reconnecting from new ports): the latest few are kept
    for port in range(40000, 40000 + MAX_HOPS + 3):
        r.learn(LISTEN, ("10.0.0.2", port), 254, 190)
    got = r.hops(COMP, "COMMAND_ACK", (1, 191), 254, 190, LINKS)
    assert got == [(LISTEN, ("10.0.0.2", p)) for p in range(40003, 40003 + MAX_HOPS)]
