//! `toposurfel eval` (not built yet: the subcommand reports that instead of pretending to work).

/// Flags of `toposurfel eval`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("'toposurfel eval' is not implemented in this version")
}
