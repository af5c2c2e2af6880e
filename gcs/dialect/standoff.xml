<?xml version="1.0"?>
<!--
  standoff: private MAVLink 2 dialect of the standoff ground station.

  It is ardupilotmega.xml (itself common.xml plus ArduPilot's messages) plus one message,
  BEARING_REPORT, sent by a UAV's bearing-only sensor. ardupilotmega.xml, common.xml,
  standard.xml, minimal.xml, uAvionix.xml, icarous.xml, loweheiser.xml, cubepilot.xml and
  csAirLink.xml next to this file are unmodified copies of the definitions shipped with pymavlink
  2.4.50 (pymavlink/dialects/v20/); mavgen resolves <include> relative to this file, so they
  must stay in this folder.

  Message id choice (BEARING_REPORT = 1001000; block 1001000 - 1001099 reserved for standoff):
    MAVLink 2 message ids are 24 bit (0 - 16777215). The MAVLink guide ("How to Define MAVLink
    Messages & Enums", section "Message Id Ranges") and the comments of all.xml list the public
    allocations: MAVLink 1 range 0 - 255 (must not be used by new messages), common.xml
    300 - 10000 (ASLUAV 8000 - 8999 inside it), uAvionix 10001 - 10999 (loweheiser
    10150 - 10199), ardupilotmega 11000 - 11999, marsh 24400 - 24499, icarous 42000 - 42999,
    cubepilot/Herelink 50000 - 50099, ras_a 51000 - 51999, csAirLink 52000 - 52099,
    stemstudios 52600 - 52609, "next range to allocate" 52100 - 59999, storm32 60000 - 60049,
    AVSSUAS 60050 - 60099. The guide says a private dialect may use any range. 1001000 is far
    above every public range and the block the project hands out next, so this dialect can be
    merged with ardupilotmega.xml or all.xml without a clash, and it is well below the 24-bit
    limit.
-->
<mavlink>
  <!-- ardupilotmega.xml is common.xml plus ArduPilot's own messages (AHRS, AHRS2, MEMINFO,
       SIMSTATE, WIND, EKF_STATUS_REPORT, ...), so a real ArduPilot's telemetry decodes; PX4
       speaks common.xml. Version is taken from common.xml. -->
  <include>ardupilotmega.xml</include>
  <dialect>100</dialect>
  <messages>
    <message id="1001000" name="BEARING_REPORT">
      <description>One detection of a bearing-only sensor scan. A scan with n detections is sent as n messages with the same scan_seq and index 0..n-1, count = n, in any order. A scan with no detection is sent as ONE message with count = 0 (index and the angle fields are then ignored and should be 0), so that an empty scan is explicit. The sensor position is not in the message: the receiver interpolates the vehicle's GLOBAL_POSITION_INT to time_usec. Angles are earth-referenced (vehicle-carried local NED frame), not body-relative.</description>
      <field type="uint64_t" name="time_usec" units="us">Scan time: microseconds since vehicle boot, the clock of GLOBAL_POSITION_INT.time_boot_ms (time_usec / 1000 is comparable with time_boot_ms).</field>
      <field type="uint32_t" name="scan_seq">Scan sequence number, incremented by one per scan of this sensor (wraps at 2^32).</field>
      <field type="uint8_t" name="index">Detection index within the scan, 0..count-1. Ignored when count = 0.</field>
      <field type="uint8_t" name="count">Number of detections in this scan (0: empty scan).</field>
      <field type="float" name="azimuth" units="rad">Compass bearing from the sensor to the detection in the local NED frame at the vehicle: clockwise from true north, in [0, 2*pi).</field>
      <field type="float" name="elevation" units="rad">Elevation of the detection above the local horizontal plane, positive up, in [-pi/2, pi/2].</field>
      <field type="float" name="azimuth_std" units="rad">Standard deviation of azimuth (1 sigma), &gt; 0.</field>
      <field type="float" name="elevation_std" units="rad">Standard deviation of elevation (1 sigma), &gt; 0.</field>
    </message>
  </messages>
</mavlink>
