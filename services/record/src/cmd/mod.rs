//! The recording layer's commands; each exposes an `Args` (clap) and `run(args)`.

pub mod echo;
pub mod inspect;
pub mod record;
pub mod replay;
pub mod top;
