"""The companion-computer daemon: reads the vehicle's state over MAVLink, follows the mission it downloads, flies a
control law from ``quadlaws`` and sends motor outputs back; telemetry and commands over MQTT."""
