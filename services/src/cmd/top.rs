//! `rop top`: placeholder until it is built (issue 7).

/// Arguments of `rop top`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `rop top`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("rop top is not built yet")
}
