//! `rop bridge`: carries chosen services of a run to the bridges of the other hosts of a
//! link over Zenoh, and publishes what they send that this side accepts; `rop link certs`
//! makes the link's certificates.
//!
//! The datalink of the report (gcs, onboard1 and onboard2 exchanging `extman0`, replan
//! commands and the trajectory) as one Zenoh peer per host, each host's bridge listening
//! and/or connecting to the others (`--listen`, `--connect`; no scouting: the peers are the
//! ones named). Zenoh does the transport: links over TLS, QUIC or a serial line (or TCP),
//! their reliability, fragmentation, batching, congestion control, priorities and
//! keepalives.
//!
//! **On the wire.** Service `rop/X` travels on key `rop/LINK/X` (see [`keys`]); each sample
//! is the CDR message the recording holds for it (`run.mcap`: encapsulation `00 01 00 00`,
//! the 32-byte rop header, the payload), with the Zenoh encoding `application/cdr;TYPE`
//! (`TYPE` the versioned rop type name, e.g. `rop.ExtMan0.v1`). The ROS 2 message
//! definition of every sent service's type is answered on `rop/LINK/schema/X`, so any Zenoh
//! client can decode the traffic. Commands (`rop/gcs/`) go at high priority, express, and
//! wait for room when the link is congested; other services are dropped there unless
//! `--block` names them.
//!
//! **Security.** By default the link is mutual TLS: every host's certificate is signed by
//! the link's own CA (`rop link certs`), so a peer without one, or with one of another CA,
//! cannot connect. Zenoh's access control then lets each peer publish only what its role
//! may, by its certificate's common name (`--ground-hosts`: commands; `--aircraft-hosts`:
//! state, trajectories, status); everything else it sends is dropped by Zenoh before rop
//! sees it. `--insecure` is plain TCP with none of this, and says so loudly.
//!
//! **Serial links** (`serial/DEVICE#baudrate=N`, a radio modem as the link; see
//! [`serial`]) carry no TLS: the host that opens one (the ground) proves its password
//! (`rop link certs` writes one per host) to the one that accepts it (the aircraft), whose
//! access control knows it by that user name and gives it its role's rights, the same as
//! its certificate's on TLS. The ground gives the peer at the end of its serial line the
//! aircraft's rights (Zenoh tells the opener nothing that names the other side). After the
//! open the line is neither encrypted nor integrity-protected by Zenoh (that is the
//! modem's job), and the bridge warns so at start.
//!
//! **Admission.** What comes in is checked before anything local sees it, and refused
//! (counted, the first of each service logged and reported) when:
//!
//! 1. it is not a rop CDR message (*malformed*: its encoding, its length, its encapsulation);
//! 2. the service is host-local (`rop/clock/`: the lockstep protocol never crosses hosts),
//!    or the run is in lockstep (nothing from another host's clock may join its ticks);
//! 3. its type is not a rop message type of this build, is not the type rop gives that
//!    service, or its size differs;
//! 4. the sample fails [`rop_contracts::msg::Message::check`] (a NaN, a count beyond its array);
//! 5. its sequence number is not newer than the last published from its source (*stale*;
//!    a gap counts as *lost*).
//!
//! Only `--receive`'s services are subscribed to, so nothing else is even carried to this
//! host. An accepted sample is published with its header as sent (sequence, tick, time,
//! source), so local subscribers count the link's losses like any other. Exact `--receive`
//! names of rop's own services are created at start, so local readers can subscribe
//! before the link is up.
//!
//! **Lockstep.** From a lockstep run the bridge sends as a lagging participant (`--slot`,
//! set by `rop run`): the run never outruns it. `--rate` thins a service in the samples'
//! own time and numbers the kept ones anew; it is rop's and not Zenoh's downsampling
//! because Zenoh's counts wall time (a lockstep run 300 times faster than real time would
//! be thinned 300 times too much) and leaves sequence gaps the far side would count as
//! losses.
//!
//! **Supervision.** Each bridge holds a liveliness token `rop/LINK/alive/HOST/ADDR`; Zenoh
//! withdraws it when the bridge ends or its link's lease (`--link-timeout-s`) runs out
//! without a word. A token's going and coming back are the link's loss and return: logged,
//! counted, and published on this host's bus as one `LinkStatus` per peer host
//! (`rop/health/link`, not in lockstep), with a second token, `rop/LINK/hears/HOST/PEER`,
//! telling each peer that it is heard. What the bridge did is in its report (stdout, and
//! `--report FILE`).

#![forbid(unsafe_code)]

mod args;
pub mod certs;
pub mod config;
mod decimate;
pub mod keys;
mod receive;
pub mod refusals;
mod report;
mod run;
mod send;
pub mod serial;
mod stop;

pub use args::{Args, HOST_LOCAL, MAX_REPORTED, MAX_SERVICES, OTHERS, check};
pub use certs::{CertsArgs, LinkCommand, run_link};
pub use report::{LinkReport, PeerReport, Received, ReceivedService, Report, Sent, SentService};
pub use run::run;
pub use send::encoding_of;
