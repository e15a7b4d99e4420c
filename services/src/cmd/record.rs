//! `rop record`: placeholder until it is built (issue 7).

/// Arguments of `rop record`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `rop record`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("rop record is not built yet")
}
