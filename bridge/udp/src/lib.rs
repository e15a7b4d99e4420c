//! `rop bridge`: carries chosen services of a run to a peer bridge on another host, over
//! UDP, and publishes what the peer sends that this side accepts.
//!
//! The datalink of the report (gcs, onboard1 and onboard2 exchanging `extman0`, replan
//! commands and the trajectory in `ExtTraj[0..19]` chunks) as a gateway: one bridge per
//! host, each the other's `--peer`. What goes out (`--send`) is found by name among the
//! run's services as they appear, received zero-copy and split into datagrams in the wire
//! form of [`rop_bridge`] (a trajectory sample's unused points are not sent). What comes in
//! is checked before anything local sees it, in this order, and refused (counted, the
//! first of each service logged and reported) when:
//!
//! 1. the datagram is not from `--peer` (*foreign*) or does not decode (*corrupt*: magic,
//!    version, CRC-32, every length; the error names the field and its offset);
//! 2. the service is not accepted by `--receive`, or is host-local (`rop/clock/`: the
//!    lockstep protocol never crosses hosts);
//! 3. its type is not a rop message type of this build, is not the type rop gives that
//!    service, or its size differs;
//! 4. the sample fails [`rop_contracts::msg::Message::check`] (a NaN, a count beyond its array);
//! 5. its sequence number is not newer than the last published from its source (*stale*:
//!    UDP may duplicate and reorder; a gap counts as *lost*).
//!
//! An accepted sample is published with its header as sent (sequence, tick, time, source),
//! so local subscribers count the link's losses like any other. Exact `--receive` names of
//! rop's own services are created at start, so local readers can subscribe before the link
//! is up. The bridge is not a lockstep participant: it moves samples in wall time (a
//! real-time run, a HIL rig, a ground station), and what it does is in its report (stdout,
//! and `--report FILE`).
//!
//! The link itself is supervised: the sending thread sends the peer a keepalive every
//! `--keepalive-s` (this side's `LinkStatus` as a sample of `LINK_STATUS`, so the peer
//! learns whether it is heard, and the echo of the peer's last keepalive, for the round
//! trip); the receiving side's `LinkMonitor` calls the link lost after
//! `--link-timeout-s` without a valid datagram and restored at the next, logs both, and
//! publishes the status on this host's bus (not in lockstep). `--rate` thins a service
//! for a narrow link and numbers the samples kept anew.

#![forbid(unsafe_code)]

mod args;
mod decimate;
mod receive;
mod report;
mod run;
mod send;
mod shared;

pub use args::{Args, HOST_LOCAL, MAX_REPORTED, MAX_SERVICES, OTHERS, check};
pub use report::{LinkReport, Received, ReceivedService, Report, Sent, SentService};
pub use run::run;
