"""MAVLink software-in-the-loop: the vehicle and the controller as separate processes.

Processes and commands
======================
``quadftc vehicle``     the plant, faults, ground-station endpoint (``vehicle_node.py``; its jobs
                       in ``simlink``, ``commands``, ``params``, ``telemetry``, ``failsafe``, ``relay``)
``quadftc controller``  one control law behind the sim link (``controller_node.py``)
``quadftc run``         both per law, the scenario driven over MAVLink, MCAP, report (``run.py``)
``quadftc fault``       MAV_CMD_INJECT_FAILURE by hand against a running vehicle (``fault_cmd.py``)

Ports (all on 127.0.0.1 by default; every endpoint takes a pymavlink-style connection string
``udpin:HOST:PORT`` / ``udpout:HOST:PORT`` / ``tcp:HOST:PORT`` / ``tcpin:HOST:PORT``; ``udpin``
with port 0 binds a free port)

====== ========= =============================== ================================ ==========================
port   transport direction                       default option                   who
====== ========= =============================== ================================ ==========================
4560   UDP       controller -> vehicle (vehicle  ``vehicle --sim udpin:…:4560``   sim link: HIL_STATE_QUATERNION
                 binds, answers the sender)      ``controller --sim udpout:…:4560`` / HIL_ACTUATOR_CONTROLS
14550  UDP       vehicle -> ground station       ``vehicle --gcs udpout:…:14550`` QGroundControl, MAVProxy
                 (GCS listens, vehicle replies                                     (like PX4/ArduPilot SITL)
                 to where the GCS sends from)
4560   TCP       autopilot -> simulator          ``vehicle --px4 tcpin:…:4560``   PX4's simulator protocol:
                 (simulator listens)             ``controller --px4 tcp:…:4560``  HIL_SENSOR / HIL_GPS /
                                                                                   HIL_STATE_QUATERNION /
                                                                                   HIL_ACTUATOR_CONTROLS
                                                                                   (``px4link.py``,
                                                                                   ``px4_autopilot.py``)
14580  UDP       script -> vehicle (vehicle      ``vehicle --cmd udpin:…:14580``  ``quadftc fault``, scripts:
                 binds, answers the sender)      ``fault --connect udpout:…:14580`` commands/params, no stream
free   UDP       as 4560 and 14580               ``run`` passes ``udpin:…:0``      ``quadftc run`` (parallel
                                                                                   runs and tests never collide)
—      Unix      vehicle/controller -> run       socketpair, inherited fd         frame forwarding to MCAP
====== ========= =============================== ================================ ==========================

``quadftc run`` keeps the vehicle's GCS link at ``udpout:127.0.0.1:14550`` (``--gcs``) so a
flight can be watched in QGroundControl; ``--gcs none`` turns it off. udpout binds no fixed
port, so it never collides either.

System and component ids
========================
System 1 has two MAVLink components, as a PX4 vehicle with a companion computer has:

* the **vehicle**, component 1 (MAV_COMP_ID_AUTOPILOT1), HEARTBEAT MAV_TYPE_QUADROTOR /
  MAV_AUTOPILOT_GENERIC: telemetry, commands, and its own parameter list, SIM_* only (ten
  entries, fixed: a ground station that asks before any controller is connected gets the
  complete list, and its count never changes);
* the **controller**, component 191 (MAV_COMP_ID_ONBOARD_COMPUTER), HEARTBEAT
  MAV_TYPE_ONBOARD_CONTROLLER / MAV_AUTOPILOT_INVALID (no ground station takes it for a second
  vehicle: pymavlink, MAVProxy and MAVSDK all skip such heartbeats when looking for one), with
  its gains as its own parameter list (names from the law's MAVLink prefix, ``NN_LAMBDA1``).

The controller talks only on the private sim link; the vehicle forwards its frames unchanged
like a MAVLink router (``relay.py``): HEARTBEAT, PARAM_VALUE, COMMAND_ACK, STATUSTEXT to every
ground-station link, NAMED_VALUE_INT to the telemetry links, ATTITUDE_TARGET in the vehicle's
stream (rate-limited); and from ground stations to the controller what is addressed to
component 191, the broadcast parameter requests, and SET_ATTITUDE_TARGET. A ground station
reads and writes gains with the standard parameter protocol on component 191 (``law.set_param``
checks a write; a refusal answers the old value and a STATUSTEXT). With a signing key the
controller obeys only signed frames, so reading its gains then takes a signing ground station.
A controller restarted with another law is a different parameter list on the same component.

Messages
========
======================== ================ ================ ======================= =============================================
message                  sender           receiver         rate                    meaning
======================== ================ ================ ======================= =============================================
HIL_STATE_QUATERNION     vehicle          controller       every step (lockstep:   truth state at wire precision
                                                           sim time; re-sent after (``core.wire.encode_state``), time_usec =
                                                           SIM_TIMEOUT_MS)         simulated time
HIL_ACTUATOR_CONTROLS    controller       vehicle          one per state           controls[0..3] in [0, 1], time_usec echoes
                                                                                   the state, flags = LOCKSTEP, mode = SAFETY_ARMED
                                                                                   | CUSTOM_MODE_ENABLED
HEARTBEAT                controller       vehicle (-> GCS) 5 Hz wall               liveness (ONBOARD_CONTROLLER, INVALID), comp 191
HEARTBEAT                vehicle          controller       5 Hz wall               liveness, paused or not
NAMED_VALUE_INT c_*      controller       vehicle (-> GCS) 1 Hz wall               the controller's drop counters, c_denied,
                                                                                   c_stale (older states ignored)
PARAM_REQUEST_*/         GCS              vehicle -> ctl   on request              the controller's gains (component 191)
 PARAM_SET
PARAM_VALUE              controller       vehicle -> GCS   on request / after set  gain values, the controller's index and count
ATTITUDE_TARGET          controller       vehicle (-> GCS) 20 Hz of sim time       reference attitude (NED quaternion), rates,
                                                           (GCS: <= 10 Hz wall)    normalised thrust
STATUSTEXT               controller       vehicle (-> GCS) on events               refused gains/setpoints, "flying"
SET_ATTITUDE_TARGET      GCS              vehicle -> ctl   on demand               hold this attitude (``HoldReference``); NaN,
                                                                                   inf, tilt > 1 rad refused with STATUSTEXT
HEARTBEAT                vehicle          GCS, cmd         1 Hz wall               QUADROTOR, GENERIC, base_mode SAFETY_ARMED |
                                                                                   CUSTOM_MODE_ENABLED, custom_mode 0 flying /
                                                                                   1 paused, system_status ACTIVE (CRITICAL /
                                                                                   EMERGENCY: controller lost, see Failsafe)
SYS_STATUS               vehicle          GCS              1 Hz wall               sensors; MOTOR_OUTPUTS unhealthy while a motor
                                                                                   is faulty; errors_count1 late answers (real
                                                                                   time), 2 refused commands, 3 lockstep re-sends,
                                                                                   4 stale answers
ATTITUDE,                vehicle          GCS              25 Hz wall              truth attitude/rates, NED/FRD, time_boot_ms =
 ATTITUDE_QUATERNION                                                               simulated ms
LOCAL_POSITION_NED       vehicle          GCS              10 Hz wall              truth position/velocity, NED
GLOBAL_POSITION_INT      vehicle          GCS              5 Hz wall               for the map (home: PX4 SITL's, Zurich)
SERVO_OUTPUT_RAW         vehicle          GCS              10 Hz wall              motor commands as PWM 1000-2000
NAMED_VALUE_INT/FLOAT    vehicle          GCS              1 Hz wall               late, refused, resends, stale, step; rtf;
                                                                                   rx_junk rx_crc rx_unknown rx_foreign
                                                                                   rx_nosig rx_badsig rx_replay (datagrams
                                                                                   dropped, all links), denied (refusals)
NAMED_VALUE_INT "paused" vehicle          GCS, cmd         on pause, then 1 Hz     value = step index paused at (scripts wait
                                                                                   for it), with a STATUSTEXT
AUTOPILOT_VERSION        vehicle          GCS              on REQUEST_MESSAGE(148) capabilities MAVLINK2 | PARAM_FLOAT |
                                                           / REQUEST_AUTOPILOT_    COMMAND_INT | SET_ATTITUDE_TARGET
                                                           CAPABILITIES (520)
PARAM_VALUE              vehicle          GCS              on request / after set  SIM_* (10, fixed), REAL32, count/index
COMMAND_ACK              vehicle          GCS, cmd         every COMMAND_LONG/INT  ACCEPTED / DENIED / UNSUPPORTED (+STATUSTEXT
                                                                                   saying why); a retransmission (confirmation
                                                                                   > 0) of the last command is ACKed, not re-run;
                                                                                   parameters a command does not use are ignored
                                                                                   whatever they hold (MAVSDK sends NaN)
STATUSTEXT               vehicle          GCS, cmd         on events               every fault change, pauses, refusals
MISSION_COUNT            vehicle          GCS              on MISSION_REQUEST_LIST 0 (no missions: keeps QGC quiet)
======================== ================ ================ ======================= =============================================

Telemetry rates are of **wall time** (what a ground station expects, and cheap in fast
lockstep); MAV_CMD_SET_MESSAGE_INTERVAL (511) changes them. Values are the plant's truth at
the current step.

Commands the vehicle executes: MAV_CMD_INJECT_FAILURE (420), MAV_CMD_DO_PAUSE_CONTINUE (193;
param1 0 pause, 1 continue), MAV_CMD_REQUEST_MESSAGE (512), MAV_CMD_REQUEST_AUTOPILOT_
CAPABILITIES (520), MAV_CMD_GET_HOME_POSITION (410; HOME_POSITION, PX4 SITL's home),
MAV_CMD_SET_MESSAGE_INTERVAL (511; µs, 0 default, -1 off), MAV_CMD_GET_MESSAGE_INTERVAL (510;
answered with MESSAGE_INTERVAL), MAV_CMD_COMPONENT_ARM_DISARM (400; always armed: arm ACCEPTED,
disarm DENIED). Anything else: UNSUPPORTED + STATUSTEXT. The table is ``commands.py``: each
command names the parameters it reads; the others are ignored whatever they hold.

Faults: MAV_CMD_INJECT_FAILURE
==============================
param1 = FAILURE_UNIT_SYSTEM_MOTOR (101); param2 = FAILURE_TYPE: OK (0) clears, OFF (1) motor
off, SLOW (5) partial loss of effectiveness with **param4 = loss in [0, 1]** (MAVLink has no
loss-of-effectiveness type; SLOW, "motor slower than commanded", is the closest); param3 =
motor 1..4, 0 = all. Anything else (other unit or type, motor 7, loss 1.5, NaN) is DENIED,
changes nothing, and a STATUSTEXT says why. The same through parameters: SIM_MOT1_LOSS ..
SIM_MOT4_LOSS. Float32 values are read back as their shortest decimal (0.2f -> 0.2), so a
fault sent over MAVLink equals the scenario's float64 value.

Vehicle parameters
==================
SIM_MOT1_LOSS..SIM_MOT4_LOSS (0..1), SIM_LOCKSTEP (1 lockstep, 0 real time), SIM_SPEED (real-
time factor), SIM_PAUSE_AT (s; the vehicle stops before the step starting at this time, rounded
to the step; < 0 off; float32 is exact to the step for flights up to ~4000 s at 1 kHz),
SIM_TIMEOUT_MS (lockstep re-send), SIM_TIME and SIM_DT (read only).

Lockstep and landing a fault at its step
========================================
Lockstep (default): the vehicle steps only when the answer to its last state has arrived; no
answer in SIM_TIMEOUT_MS (50 ms) -> the same state again; the controller answers a repeated
time_usec from its cache without stepping the law; an answer for another time_usec is stale
and ignored. ``quadftc run`` starts the vehicle paused, and for each step k at which the
scenario has fault events (k = first step with t_s <= k dt + 1e-9, ``core.sim.simulate``'s
rule) and finally for the last step: PARAM_SET SIM_PAUSE_AT = k dt, DO_PAUSE_CONTINUE(1), wait
for NAMED_VALUE_INT "paused" = k, then the events' INJECT_FAILURE commands (each ACKed). The
over-UDP flight therefore equals ``simulate`` to the bit (tests/test_link_lockstep.py). Gain
changes or setpoints sent while running land on whichever step is current: pause first for a
deterministic change.

Real time (``--realtime``, ``--speed X``): absolute deadlines on the monotonic clock, state k
at t0 + k dt / X; the step is integrated at its deadline with the newest answer received; if the
answer to the current state has not come, the last command is held and ``late`` counted
(SYS_STATUS errors_count1, NAMED_VALUE_INT "late"). More than 0.25 s behind: the clock
restarts (``overruns``) instead of racing.

Recording
=========
The vehicle and the controller forward every frame they send or receive, and the controller
its per-step internals, over a Unix socket pair to ``quadftc run`` (blocking back-pressure,
never loss), which writes one MCAP per flight with FlightRecorder. MCAP link names (topics
``/<link>/<tx|rx>/raw``, direction from the viewpoint of the process named):
``sim`` vehicle's side of the sim link, ``sim_ctl`` controller's side of it, ``gcs`` vehicle's
GCS link, ``cmd`` vehicle's command link, ``driver`` run's driver (the other end of ``cmd``).
JSON topics: ``/controller/internals`` (per step: t_s, attitude, reference, error (wrapped),
torque, thrust, motors, and the law's internals s, eta_hat, h_hat, w_norm, k_hat as present),
``/vehicle/faults`` (t_s, step, loss[4] at start and on every change). log_time = simulated
time in ns. Metadata ``quadftc.run`` (settings) and ``quadftc.link.stats`` (each process's
frame counts and counters); attachments: the scenario and vehicle TOML files.

Bad input, peers, counters (``guard.py``)
========================================
Every datagram is parsed on its own; one that yields no accepted message is dropped and counted
once by reason (junk, crc, unknown, foreign, unsigned, badsig, replay): NAMED_VALUE_INT rx_*
above, SYS_STATUS ``errors_comm`` (their sum), ``quadftc.link.stats`` (per link). Valid frames
with unusable content are refused where the protocol has a refusal (COMMAND_ACK DENIED /
UNSUPPORTED + STATUSTEXT, PARAM_VALUE with the old value + STATUSTEXT, STATUSTEXT for
setpoints), counted as ``denied``. Peers: a ``udpout`` link talks to its one address only; the
vehicle's sim port keeps the first controller that sent a valid (with a key: signed) frame and
lets another address take over only after ``--ctl-timeout-ms`` of silence; the command port
(``udpin``) keeps up to 16 ground stations: answers go to the requester, notices and the
stream to all. The controller ignores a state older than the last one it answered (a late
duplicate: stepping the law on it would break lockstep) unless it is a new flight (the vehicle
was silent for ``--vehicle-timeout-ms`` before it, time went back by more than 1 s, or five
older states came in a row): then it resets the law.

Failsafe (controller or vehicle lost)
=====================================
No frame from the controller for ``--ctl-timeout-ms`` (500 ms wall): STATUSTEXT CRITICAL
"Controller lost", HEARTBEAT system_status MAV_STATE_CRITICAL (lockstep) or
MAV_STATE_EMERGENCY (real time), at once. Lockstep: the simulation holds at the current step
and keeps re-sending its state (nothing is integrated without an answer). Real time: the last
command is held for those 500 ms (as for any late answer), then every motor gets the hover
command (m g / 4 K_th: hover thrust, zero commanded torque) - with a faulty motor or a
disturbance the vehicle will tilt and drift: it is a simulator failsafe, not a recovery. A
controller (the same or a new process, any port) that talks again: STATUSTEXT "Controller
reconnected", ACTIVE, the vehicle re-reads its gains; a new process starts its law afresh, so
a lockstep flight with a restart differs from one without. The controller, when the vehicle
goes silent, only waits (it answers states, it never commands on its own; heartbeats go on at
5 Hz so a vehicle restarted on the same port finds it).

Signing (``signing.py``) and impairment (``impair.py``)
=====================================================
With a key (``--signing-key-file PATH`` or ``$QUADFTC_SIGNING_KEY``: 64 hex digits or a
passphrase, whose SHA-256 is the key) every frame a process sends is signed (link id = the
link number above, timestamp from the wall clock). The sim link accepts signed frames only;
the ground-station links accept COMMAND_LONG/INT (except REQUEST_MESSAGE and
REQUEST_AUTOPILOT_CAPABILITIES), PARAM_SET, PARAM_EXT_SET, SET_ATTITUDE_TARGET and SETUP_SIGNING
(never executed) only signed; HEARTBEAT, parameter reads and requests may come unsigned, and
the telemetry, signed, is readable without the key. A signed frame with a bad signature or an
old timestamp (per sysid, compid, link id; a new stream at most one minute behind) is dropped.
``--impair loss=,dup=,reorder=,delay_ms=,jitter_ms=,seed=`` impairs a process's sends on the
sim link (``quadftc run --impair`` both, ``--impair-side``); dropped datagrams are not recorded
as sent, duplicates twice, delayed ones at hand-off.
"""
