//! `toposurfel render` (not built yet: the subcommand reports that instead of pretending to work).

/// Flags of `toposurfel render`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("'toposurfel render' is not implemented in this version")
}
