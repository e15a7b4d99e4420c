//! `rop echo`: placeholder until it is built (issue 7).

/// Arguments of `rop echo`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `rop echo`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("rop echo is not built yet")
}
