//! `rop plan`: placeholder until its library lands.

/// Arguments of `rop plan`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `rop plan`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("rop plan is not built yet")
}
