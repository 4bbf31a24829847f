"""The vehicle's MAVLink face, one module per microservice (as the MAVLink guide and MAVSDK).

==============  ==================================================================
``url``         connection strings parsed into typed link addresses
``transport``   UDP in/out, TCP server/client, serial byte transports with peers; an
                in-process loop (tests whose point is a service, not the network)
``link``        transport + pymavlink codec (one parser per peer, never raises)
``fastpath``    faster codec for the mission-transfer messages (same bytes)
``message``     ``Peer``, ``Out``, ``Scope``, STATUSTEXT helper, target filter
``heartbeat``   HEARTBEAT, arming and custom modes
``mission``     mission upload / download / clear / current / progress
``param``       parameter table, store (persisted) and protocol
``command``     COMMAND_LONG / COMMAND_INT, AUTOPILOT_VERSION
``telemetry``   streams to ground stations, built from a plant snapshot
``hil``         controller link: HIL_STATE_QUATERNION, HIL_SENSOR, ODOMETRY out;
                HIL_ACTUATOR_CONTROLS in
``manual``      MANUAL_CONTROL (joystick) in MANUAL mode
``signing``     MAVLink 2 signing key and policy
``persist``     atomic JSON files (mission, parameters)
``tlog``        .tlog recorder
``vehicle``     ``Autopilot``: all services behind one sans-IO router
``client``      the blocking ground station (``GroundStation``: HEARTBEAT, params,
                missions, commands) and its mission client (demo, tests, tools)
==============  ==================================================================

Services are sans-IO: ``handle(msg, peer, now) -> list[Out]`` and ``poll(now) -> list[Out]``;
``ruvifist_hil/simulator/server.py`` owns sockets and the clock. See ``docs/mavlink.md``.
"""
