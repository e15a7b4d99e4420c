//! rop-bridge: gateways from the shared-memory bus to other hosts (the datalink). Not built yet.
