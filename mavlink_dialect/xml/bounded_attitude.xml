<?xml version="1.0"?>
<mavlink>
  <!--
    bounded_attitude: MAVLink dialect of the bounded quaternion attitude autopilot,
    its quadrotor SITL and ground station.

    Message id range: 61000 - 61099 (private, MAVLink 2 only).
    Why this range: the MAVLink guide ("Message Id Ranges") and the comments of
    all.xml allocate ids per dialect: common.xml 300-10000 (plus OpenDroneID
    12900-12920), uAvionix 10001-10999, loweheiser 10150-10199, ardupilotmega
    11000-11999, test/python_array_test 17000-17158, marsh 24400-24499,
    icarous 42000-42999, cubepilot 50000-50099, ras_a 51000-51999,
    csAirLink 52000-52099, stemstudios 52600-52609, storm32 60000-60049,
    AVSSUAS 60050-60099; development.xml uses ids inside the common range and
    52100-59999 is the window from which the next public ranges are allocated.
    61000-61099 is above all of these, and below 65536 so the ids still fit the
    uint16 message_id fields of common messages such as MESSAGE_INTERVAL.

    bounded_attitude_compat.xml carries PROTOCOL_VERSION (id 300), which the
    common.xml bundled with pymavlink 2.4.50 lacks. The generator in this
    package drops that include when the bundled definitions already have it.
  -->
  <include>common.xml</include>
  <include>bounded_attitude_compat.xml</include>
  <enums>
    <enum name="MAV_CMD">
      <entry value="61000" name="MAV_CMD_BA_DISTURBANCE" hasLocation="false" isDestination="false">
        <description>Inject a disturbance into the simulator now, in body axes (FRD): the COMMAND_LONG form of BA_DISTURBANCE, for ground stations that can send raw commands (MAVProxy "long", MAVSDK's raw command). The autopilot forwards it to the simulator and ACKs it. Command id 61000, in this dialect's private range 61000-61099 (see the top of this file).</description>
        <param index="1" label="Torque X">Torque about body x (N m).</param>
        <param index="2" label="Torque Y">Torque about body y (N m).</param>
        <param index="3" label="Torque Z">Torque about body z (N m).</param>
        <param index="4" label="Force X">Force along body x (N).</param>
        <param index="5" label="Force Y">Force along body y (N).</param>
        <param index="6" label="Force Z">Force along body z (N).</param>
        <param index="7" label="Duration" units="s" minValue="0">Duration (s).</param>
      </entry>
      <entry value="61001" name="MAV_CMD_BA_SIM_RESET" hasLocation="false" isDestination="false">
        <description>Reset the simulated vehicle to a new initial state without restarting a process. Sent to the autopilot, which disarms, returns to STABILIZED, clears its references and estimators, forwards the command to the simulator (over the HIL link) and ACKs once samples of the new state arrive. The simulator keeps its simulated time running forward, holds the vehicle at the new state until it is armed again, and restarts its sensor noise sequences from its seed, so that a flight after a reset repeats a flight after a start. NaN in a param keeps the current value. Command id 61001 (see MAV_CMD_BA_DISTURBANCE).</description>
        <param index="1" label="Roll" units="deg">Initial roll (deg), NaN: keep.</param>
        <param index="2" label="Pitch" units="deg">Initial pitch (deg), NaN: keep.</param>
        <param index="3" label="Yaw" units="deg">Initial yaw (deg), NaN: keep.</param>
        <param index="4" label="Roll rate" units="deg/s">Initial body rate about x (deg/s), NaN: keep.</param>
        <param index="5" label="Pitch rate" units="deg/s">Initial body rate about y (deg/s), NaN: keep.</param>
        <param index="6" label="Yaw rate" units="deg/s">Initial body rate about z (deg/s), NaN: keep.</param>
        <param index="7" label="Height" units="m" minValue="0">Initial height above ground (m), NaN: keep.</param>
      </entry>
      <entry value="61002" name="MAV_CMD_BA_SIM_SETUP" hasLocation="false" isDestination="false">
        <description>Set up the simulator for the flights that follow, without restarting a process: its noise seed, the sensor noise on or off, the test stand (translation locked) and the rate-gyro range. Sent to the autopilot, which forwards it to the simulator (over the HIL link) and relays the simulator's one COMMAND_ACK. Nothing changes in flight: the setup is stored and takes effect at the next MAV_CMD_BA_SIM_RESET, after which a flight repeats, to the bit, a flight of a simulator started with the same options (sitl serve --seed S [--no-noise] [--test-stand] [--rate-range-deg-s X,Y,Z]). NaN in a param keeps what is in force. A bad value is DENIED with a STATUSTEXT naming the param and the rule; TEMPORARILY_REJECTED without a simulator. Command id 61002 (see MAV_CMD_BA_DISTURBANCE).</description>
        <param index="1" label="Seed low" minValue="0" maxValue="16777215" increment="1">Noise seed, low 24 bits (an integer as a float; seed = low + high * 2^24), NaN: keep.</param>
        <param index="2" label="Seed high" minValue="0" maxValue="16777215" increment="1">Noise seed, high 24 bits (an integer as a float), NaN: keep. With one of param1-2 NaN the other half is kept.</param>
        <param index="3" label="Noise" minValue="0" maxValue="1" increment="1">Sensor noise (AHRS and barometer noise, bias and drift): 1 on, 0 off, NaN: keep.</param>
        <param index="4" label="Test stand" minValue="0" maxValue="1" increment="1">Test stand: 1 translation locked (quadrotor only, DENIED on the rigid body), 0 free, NaN: keep.</param>
        <param index="5" label="Roll rate range" units="deg/s" minValue="0">Rate-gyro range about x (deg/s, 10..5000); 0: the vehicle's own, NaN: keep.</param>
        <param index="6" label="Pitch rate range" units="deg/s" minValue="0">Rate-gyro range about y (deg/s, 10..5000); 0: the vehicle's own, NaN: keep.</param>
        <param index="7" label="Yaw rate range" units="deg/s" minValue="0">Rate-gyro range about z (deg/s, 10..5000); 0: the vehicle's own, NaN: keep.</param>
      </entry>
      <entry value="61003" name="MAV_CMD_BA_GCS_LOCKSTEP" hasLocation="false" isDestination="false">
        <description>Join or leave the autopilot's lockstep with its simulator (the lockstep gate). While a ground station is joined, the autopilot runs control step k+1 only after that station answered the BA_LOCKSTEP of step k, so whatever it sends in reaction to a step's telemetry is applied at the next step, whatever the machine's load: scripted flights repeat to the bit. ACCEPTED; DENIED with a STATUSTEXT when the autopilot is not in lockstep with a simulator (in real time a ground station must never delay a control step); TEMPORARILY_REJECTED while another station holds the gate. The station leaves with param1 0, when its link times out, or when it does not answer a BA_LOCKSTEP within COM_LS_GCS_T seconds of wall time (a STATUSTEXT warning; the vehicle goes on). Command id 61003 (see MAV_CMD_BA_DISTURBANCE).</description>
        <param index="1" label="Join" minValue="0" maxValue="1" increment="1">1: join the lockstep, 0: leave it.</param>
      </entry>
    </enum>
    <enum name="BA_DISTURBANCE_FRAME">
      <description>Frame in which the torque and force of a BA_DISTURBANCE are expressed.</description>
      <entry value="0" name="BA_DISTURBANCE_FRAME_BODY_FRD">
        <description>Body frame, Forward-Right-Down, rotating with the vehicle.</description>
      </entry>
      <entry value="1" name="BA_DISTURBANCE_FRAME_WORLD_NED">
        <description>World frame, North-East-Down, fixed.</description>
      </entry>
    </enum>
    <enum name="BA_DISTURBANCE_TIME_BASE">
      <description>What the start_time_usec of a BA_DISTURBANCE counts from.</description>
      <entry value="0" name="BA_DISTURBANCE_TIME_BASE_SIMULATION">
        <description>Simulated time since the simulation start (the time_usec of the simulator's samples); 0: apply now.</description>
      </entry>
      <entry value="1" name="BA_DISTURBANCE_TIME_BASE_RELEASE">
        <description>Microseconds after the release: the start of the first control period flown armed since the simulator's start or its last MAV_CMD_BA_SIM_RESET (with the hold, the period its STATUSTEXT "sim: released at t=... s" names; without it, --no-hold, no text is sent); 0: at the release itself. Sent before the release (e.g. before arming), the disturbance waits and acts from that period on; after it, a start in the past applies for what is left.</description>
      </entry>
    </enum>
    <enum name="BA_AXIS_SATURATION" bitmask="true">
      <description>Bitmask of the body axes (FRD) on which the control torque was saturated. Bit i is axis i of gamma_nm.</description>
      <entry value="1" name="BA_AXIS_SATURATION_X">
        <description>Body x (roll) torque saturated.</description>
      </entry>
      <entry value="2" name="BA_AXIS_SATURATION_Y">
        <description>Body y (pitch) torque saturated.</description>
      </entry>
      <entry value="4" name="BA_AXIS_SATURATION_Z">
        <description>Body z (yaw) torque saturated.</description>
      </entry>
    </enum>
    <enum name="BA_CONTROLLER_FAULT" bitmask="true">
      <description>Bitmask of controller fault conditions.</description>
      <entry value="1" name="BA_CONTROLLER_FAULT_NONFINITE_INPUT">
        <description>A non-finite (NaN or infinite) input was rejected by the controller.</description>
      </entry>
      <entry value="2" name="BA_CONTROLLER_FAULT_AHRS_WATCHDOG">
        <description>The AHRS watchdog expired: no fresh attitude estimate within its timeout.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="61000" name="BA_DISTURBANCE">
      <description>Disturbance command to the simulator: apply a constant torque and force to the rigid body for duration_s seconds, starting at start_time_usec of simulated time, or after the release (time_base BA_DISTURBANCE_TIME_BASE_RELEASE: the start of the first period flown armed, so that a disturbance at the release itself reaches the simulator in time when sent before arming). A reset (MAV_CMD_BA_SIM_RESET) clears every disturbance, scheduled or waiting for the release. Units not in the MAVLink unit list are given in the field descriptions. Private bounded_attitude dialect message; ids 61000-61099 are reserved for this dialect because no published MAVLink dialect range covers them (see the comment at the top of this file).</description>
      <field type="uint8_t" name="target_system">System ID</field>
      <field type="uint8_t" name="target_component">Component ID</field>
      <field type="uint64_t" name="start_time_usec" units="us">When to apply the disturbance, counted as time_base says: simulated time since the simulation start (0: apply now), or time after the release (0: at the release).</field>
      <field type="float" name="duration_s" units="s">Duration of the disturbance.</field>
      <field type="float[3]" name="torque_nm">Torque [x, y, z] in frame, unit N.m.</field>
      <field type="float[3]" name="force_n">Force [x, y, z] in frame, applied at the centre of mass, unit N.</field>
      <field type="uint8_t" name="frame" enum="BA_DISTURBANCE_FRAME">Frame of torque_nm and force_n.</field>
      <extensions/>
      <field type="uint8_t" name="time_base" enum="BA_DISTURBANCE_TIME_BASE">What start_time_usec counts from. 0 (BA_DISTURBANCE_TIME_BASE_SIMULATION, also what a sender without this extension field gives): simulated time since the simulation start. 1 (BA_DISTURBANCE_TIME_BASE_RELEASE): time after the release. Another value is rejected by the simulator (a STATUSTEXT warning naming it).</field>
    </message>
    <message id="61001" name="BA_CONTROLLER_STATUS">
      <description>Status of the bounded attitude controller, sent at the control loop rate or lower. Loop timing fields and watchdog_trips cover every loop since the autopilot started: nothing resets them, and the period across a stall of the samples (a watchdog fault) counts as one period; only the period across a lockstep simulator reconnection (whose time restarts from 0) is not counted. Units not in the MAVLink unit list are given in the field descriptions. Private bounded_attitude dialect message; ids 61000-61099 are reserved for this dialect because no published MAVLink dialect range covers them (see the comment at the top of this file).</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (time since autopilot start).</field>
      <field type="float[3]" name="gamma_unsat_nm">Control torque [x, y, z] (body FRD) output by the law before saturation, unit N.m.</field>
      <field type="float[3]" name="gamma_nm">Control torque [x, y, z] (body FRD) after saturation, as commanded, unit N.m.</field>
      <field type="uint8_t" name="saturated" enum="BA_AXIS_SATURATION" display="bitmask">Axes on which the torque was saturated (bit i: axis i).</field>
      <field type="uint8_t" name="fault" enum="BA_CONTROLLER_FAULT" display="bitmask">Active fault conditions.</field>
      <field type="float" name="kappa">Parameter kappa of the bounded control law currently in use.</field>
      <field type="float" name="lyapunov_w">Lyapunov function value W (eq. (16)/(27) of the paper), computed with the configured inertia.</field>
      <field type="float" name="period_mean_s" units="s">Mean control loop period.</field>
      <field type="float" name="period_min_s" units="s">Minimum control loop period.</field>
      <field type="float" name="period_max_s" units="s">Maximum control loop period.</field>
      <field type="float" name="period_rms_s" units="s">Root mean square of (period - nominal period), i.e. the RMS period error (jitter and bias) about the nominal period, not about the mean.</field>
      <field type="uint32_t" name="late_count">Number of loops whose period exceeded 1.2 nominal periods.</field>
      <field type="uint32_t" name="loop_count">Number of loops executed since the autopilot started.</field>
      <extensions/>
      <field type="uint32_t" name="watchdog_trips">Number of times the AHRS samples stopped for 3 control periods (the watchdog stopped the motors) since the autopilot started.</field>
    </message>
    <message id="61002" name="BA_LOCKSTEP">
      <description>The turn of the lockstep gate (MAV_CMD_BA_GCS_LOCKSTEP). Autopilot to the joined ground station, once per control step, after every other message of that step and after what the simulator said in answer to it (its STATUSTEXT, e.g. the release): "step time_usec done, your turn". Ground station to autopilot: the same message with the time_usec it answers: "go on past time_usec"; the autopilot runs its next control step once the answered time is at least that of its last step. Private bounded_attitude dialect message (see the comment at the top of this file).</description>
      <field type="uint64_t" name="time_usec" units="us">Simulated time of the control step (the time_usec of its HIL_ACTUATOR_CONTROLS).</field>
      <field type="uint8_t" name="target_system">System ID</field>
      <field type="uint8_t" name="target_component">Component ID</field>
    </message>
  </messages>
</mavlink>
