"""CAN front end: log readers, J1939 identifiers and transport protocol, DBC-driven decoding."""
