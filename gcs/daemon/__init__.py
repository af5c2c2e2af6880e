"""The MAVLink ground-station daemon (``standoff-gcs run``).

Small modules, one concern each: :mod:`.vehicles` (discovery, sysid -> mission UAV, telemetry),
:mod:`.scans` (BEARING_REPORTs gathered by scan time), :mod:`.setpoints` (guided commands resent
until acknowledged), :mod:`.runner` (the loop around the one pipeline), :mod:`.cli`.
"""
