//! `rop inspect`: placeholder until it is built (issue 7).

/// Arguments of `rop inspect`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `rop inspect`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("rop inspect is not built yet")
}
