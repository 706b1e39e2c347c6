//! `toposurfel metrics` (not built yet: the subcommand reports that instead of pretending to work).

/// Flags of `toposurfel metrics`.
#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("'toposurfel metrics' is not implemented in this version")
}
