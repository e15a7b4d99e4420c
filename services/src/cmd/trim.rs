//! `rop trim`: placeholder until its library lands.

/// Arguments of `rop trim`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `rop trim`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("rop trim is not built yet")
}
