"""The MAVLink ground-station daemon (``standoff-gcs run``).

Small modules, one job each, passing typed values: :mod:`.runner` (the loop around the one
pipeline), :mod:`.dispatch` (each message taken or refused, the reason returned),
:mod:`.vehicles` (discovery, sysid -> mission UAV, telemetry), :mod:`.clock` (each vehicle's clock
on one fleet clock), :mod:`.scans` (BEARING_REPORTs gathered by scan time), :mod:`.inputs` (a
step's pipeline input and setpoints), :mod:`.setpoints` (guided commands resent until
acknowledged), :mod:`.modes` and :mod:`.engage` (mode changes; the engage state machine),
:mod:`.health` and :mod:`.problems` (what is wrong, said once), :mod:`.run_log` and
:mod:`.gcs_log` (the run log), :mod:`.time_answers` (answers to a vehicle's TIMESYNC),
:mod:`.resume` and :mod:`.checkpoint` (restart), :mod:`.cli`.
"""
