//! pcs-client's integration tests, one binary (one link) for all; each file
//! here is a module. Every module uses its own multicast groups and ports,
//! so all of them run in parallel.

mod hostile;
mod loopback;
mod lossy_network;
mod rng;
