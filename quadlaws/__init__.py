"""Control laws, and the framework that flies them: the reference generator, the cascade (Eq. 4), CISMC (Eqs. 5-7)
and PID (Eq. 8) channel controllers, the paper's actuator saturation filter, AFTC's fault detection and allocation,
the law contract (``quadlaws.law``) and the registry of the ``quadftc.laws`` entry-point group.

A library with no I/O of its own: the companion daemon and the in-process lab both fly these laws, so it imports
``quadrotor`` only, never asyncio, MAVLink or MQTT (docs/contributing.md, "Layers")."""
