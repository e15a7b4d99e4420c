//! `rop sim`: placeholder until its library lands.

/// Arguments of `rop sim`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `rop sim`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("rop sim is not built yet")
}
