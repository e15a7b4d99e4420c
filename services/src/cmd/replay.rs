//! `rop replay`: placeholder until it is built (issue 7).

/// Arguments of `rop replay`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `rop replay`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("rop replay is not built yet")
}
