<?xml version="1.0"?>
<mavlink>
  <!--
    Upstream MAVLink definitions missing from the common.xml bundled with the
    installed pymavlink: field for field as upstream defines them (names, types,
    order), so the CRC_EXTRA matches: PROTOCOL_VERSION (minimal.xml) 217,
    COMPONENT_METADATA (common.xml) 182, COMPONENT_INFORMATION (common.xml) 0,
    AVAILABLE_MODES 134, CURRENT_MODE 193, AVAILABLE_MODES_MONITOR 30 (the
    bundled XML has the standard modes protocol's enums and command, not its
    messages), ESC_INFO 251, ESC_STATUS 10 (with their enums ESC_CONNECTION_TYPE
    and ESC_FAILURE_FLAGS, which the bundled XML lacks too; upstream's
    ESC_FAILURE_NONE = 0 is left out, as mavgen's check rejects a 0 in a bitmask:
    failure_flags 0 is no failure).
    The generator (_codegen.py) drops each message the bundled definitions
    already have, and the include when none is left.
  -->
  <enums>
    <enum name="ESC_CONNECTION_TYPE">
      <description>Indicates the ESC connection type.</description>
      <entry value="0" name="ESC_CONNECTION_TYPE_PPM">
        <description>Traditional PPM ESC.</description>
      </entry>
      <entry value="1" name="ESC_CONNECTION_TYPE_SERIAL">
        <description>Serial Bus connected ESC.</description>
      </entry>
      <entry value="2" name="ESC_CONNECTION_TYPE_ONESHOT">
        <description>One Shot PPM ESC.</description>
      </entry>
      <entry value="3" name="ESC_CONNECTION_TYPE_I2C">
        <description>I2C ESC.</description>
      </entry>
      <entry value="4" name="ESC_CONNECTION_TYPE_CAN">
        <description>CAN-Bus ESC.</description>
      </entry>
      <entry value="5" name="ESC_CONNECTION_TYPE_DSHOT">
        <description>DShot ESC.</description>
      </entry>
    </enum>
    <enum name="ESC_FAILURE_FLAGS" bitmask="true">
      <description>Flags to report ESC failures.</description>
      <entry value="1" name="ESC_FAILURE_OVER_CURRENT">
        <description>Over current failure.</description>
      </entry>
      <entry value="2" name="ESC_FAILURE_OVER_VOLTAGE">
        <description>Over voltage failure.</description>
      </entry>
      <entry value="4" name="ESC_FAILURE_OVER_TEMPERATURE">
        <description>Over temperature failure.</description>
      </entry>
      <entry value="8" name="ESC_FAILURE_OVER_RPM">
        <description>Over RPM failure.</description>
      </entry>
      <entry value="16" name="ESC_FAILURE_INCONSISTENT_CMD">
        <description>Inconsistent command failure, i.e. out of bounds.</description>
      </entry>
      <entry value="32" name="ESC_FAILURE_MOTOR_STUCK">
        <description>Motor stuck failure.</description>
      </entry>
      <entry value="64" name="ESC_FAILURE_GENERIC">
        <description>Generic ESC failure.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="300" name="PROTOCOL_VERSION">
      <description>Version and capability of protocol version. This message can be requested with MAV_CMD_REQUEST_MESSAGE and is used as part of the handshaking to establish which MAVLink version should be used on the network. Every node should respond to a request for PROTOCOL_VERSION to enable the handshaking. Library implementers should consider adding this into the default decoding state machine to allow the protocol core to respond directly.</description>
      <field type="uint16_t" name="version">Currently active MAVLink version number * 100: v1.0 is 100, v2.0 is 200, etc.</field>
      <field type="uint16_t" name="min_version">Minimum MAVLink version supported</field>
      <field type="uint16_t" name="max_version">Maximum MAVLink version supported (set to the same value as version by default)</field>
      <field type="uint8_t[8]" name="spec_version_hash">The first 8 bytes (not characters printed in hex!) of the git hash.</field>
      <field type="uint8_t[8]" name="library_version_hash">The first 8 bytes (not characters printed in hex!) of the git hash.</field>
    </message>
    <message id="395" name="COMPONENT_INFORMATION">
      <deprecated since="2022-04" replaced_by="COMPONENT_METADATA"/>
      <description>The older form of COMPONENT_METADATA: where a component's general metadata file can be fetched (and that of its peripherals). Ground stations that predate COMPONENT_METADATA request this one.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="uint32_t" name="general_metadata_file_crc">CRC32 of the general metadata file.</field>
      <field type="char[100]" name="general_metadata_uri">MAVLink FTP URI of the general metadata file, zero terminated.</field>
      <field type="uint32_t" name="peripherals_metadata_file_crc">CRC32 of the peripherals metadata file.</field>
      <field type="char[100]" name="peripherals_metadata_uri">MAVLink FTP URI of the peripherals metadata file (empty: none), zero terminated.</field>
    </message>
    <message id="397" name="COMPONENT_METADATA">
      <description>Where a component's general metadata file can be fetched over MAVLink FTP, and its CRC for caching; sent on MAV_CMD_REQUEST_MESSAGE. The general file lists the other metadata files (parameters, ...).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="uint32_t" name="file_crc">CRC32 of the general metadata file.</field>
      <field type="char[100]" name="uri">MAVLink FTP URI of the general metadata file (COMP_METADATA_TYPE_GENERAL), zero terminated.</field>
    </message>
    <message id="435" name="AVAILABLE_MODES">
      <description>One mode of the vehicle, for the standard modes protocol; MAV_CMD_REQUEST_MESSAGE param2 0 asks for every mode, i for the i-th (from 1).</description>
      <field type="uint8_t" name="number_modes">How many modes the vehicle has.</field>
      <field type="uint8_t" name="mode_index">Index of this mode, from 1.</field>
      <field type="uint8_t" name="standard_mode" enum="MAV_STANDARD_MODE">The standard mode this mode is, or MAV_STANDARD_MODE_NON_STANDARD.</field>
      <field type="uint32_t" name="custom_mode">HEARTBEAT custom_mode of this mode.</field>
      <field type="uint32_t" name="properties">Mode properties (MAV_MODE_PROPERTY bits: 1 advanced, 2 not user selectable).</field>
      <field type="char[35]" name="mode_name">Name of a non-standard mode, zero terminated (empty for a standard mode).</field>
    </message>
    <message id="436" name="CURRENT_MODE">
      <description>The mode the vehicle is in; sent on every mode change and at a low rate.</description>
      <field type="uint8_t" name="standard_mode" enum="MAV_STANDARD_MODE">The standard mode, or MAV_STANDARD_MODE_NON_STANDARD.</field>
      <field type="uint32_t" name="custom_mode">HEARTBEAT custom_mode of the current mode.</field>
      <field type="uint32_t" name="intended_custom_mode">custom_mode of the mode last commanded (it differs when a failsafe left it); 0: unknown.</field>
    </message>
    <message id="437" name="AVAILABLE_MODES_MONITOR">
      <description>Counts changes of the set of AVAILABLE_MODES: a ground station re-reads them when seq changes.</description>
      <field type="uint8_t" name="seq">Incremented whenever the set of available modes changes.</field>
    </message>
    <message id="290" name="ESC_INFO">
      <description>ESC information for lower rate streaming (recommended 1 Hz); see ESC_STATUS for the higher-rate data.</description>
      <field type="uint8_t" name="index" instance="true">Index of the first ESC in this message. minValue = 0, maxValue = 60, increment = 4.</field>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (UNIX Epoch time or time since system boot), told apart by its magnitude.</field>
      <field type="uint16_t" name="counter">Counter of data packets received.</field>
      <field type="uint8_t" name="count">Total number of ESCs in all messages of this type; fields with a higher index are invalid.</field>
      <field type="uint8_t" name="connection_type" enum="ESC_CONNECTION_TYPE">Connection type protocol for all ESC.</field>
      <field type="uint8_t" name="info" display="bitmask">Online/offline status of each ESC (bit i: ESC index + i online).</field>
      <field type="uint16_t[4]" name="failure_flags" enum="ESC_FAILURE_FLAGS" display="bitmask">Bitmap of ESC failure flags.</field>
      <field type="uint32_t[4]" name="error_count">Number of reported errors by each ESC since boot.</field>
      <field type="int16_t[4]" name="temperature" units="cdegC" invalid="[INT16_MAX]">Temperature of each ESC. INT16_MAX: if data not supplied by ESC.</field>
    </message>
    <message id="291" name="ESC_STATUS">
      <description>ESC information for higher rate streaming (recommended ~10 Hz); what changes more slowly is in ESC_INFO.</description>
      <field type="uint8_t" name="index" instance="true">Index of the first ESC in this message. minValue = 0, maxValue = 60, increment = 4.</field>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (UNIX Epoch time or time since system boot), told apart by its magnitude.</field>
      <field type="int32_t[4]" name="rpm" units="rpm">Reported motor RPM from each ESC (negative for reverse rotation).</field>
      <field type="float[4]" name="voltage" units="V">Voltage measured from each ESC.</field>
      <field type="float[4]" name="current" units="A">Current measured from each ESC.</field>
    </message>
  </messages>
</mavlink>
