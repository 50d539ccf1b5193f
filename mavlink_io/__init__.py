"""mavlink_io: everything that touches MAVLink bytes. pymavlink stays inside this package
(mavlink_io/_mav.py imports it with MAVLINK20=1 and the ardupilotmega dialect).

    samples.py     typed SI samples the monitor core consumes (PositionFix, EstimatorOutput...)
    messages.py    typed messages in wire units (Heartbeat, StatusText, CommandLong, CommandAck...)
    wire.py        Encoder (typed -> bytes), PacketParser / Packet (bytes -> raw + typed)
    decode.py      Decoder: Packet + t_ns -> samples; EstimatorMapping; DecoderStats counters
    connection.py  parse_connection_string -> LinkSpec; MavlinkLink (send typed, recv Packets)
    identity.py    companion HEARTBEAT schedule (1 Hz, ONBOARD_CONTROLLER), autopilot tracking
    streams.py     StreamRequester: SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM fallback, re-requests
    statustext.py  Severity, chunking beyond 50 bytes, reassembly
    commands.py    CommandTransaction (COMMAND_LONG/ACK state machine), run_command, MavResult
    profiles.py    autopilot profiles, custom-mode numbers, stop action -> command
    signing.py     MAVLink 2 signing key files
    tlog.py        .tlog writer and reader
    session.py     MavlinkSession: the companion's live link assembled from the above
"""
