//! `toposurfel bench`: runs named benchmarks (all, or those whose name contains a given word; a
//! word that is a whole benchmark name selects that one only) and prints one JSON object per
//! benchmark, or a table.

use crate::benches;

/// Flags of `toposurfel bench`.
#[derive(clap::Args)]
pub struct Args {
    /// Run only benchmarks whose name contains one of these words (default: all); a word that is
    /// a benchmark's whole name selects that benchmark only (`proxy_fwd_r256` is not also
    /// `gpu_proxy_fwd_r256`).
    pub names: Vec<String>,
    /// Print JSON lines instead of a table.
    #[arg(long)]
    pub json: bool,
    /// List the benchmarks and exit.
    #[arg(long)]
    pub list: bool,
    /// Timed runs per benchmark instead of each one's own count (more for a quieter median on a
    /// busy machine, or to profile the timed closure rather than its setup).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub repeats: Option<u32>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let all = benches::all();
    let selects = |word: &str, name: &str| {
        if all.iter().any(|b| b.name == word) {
            name == word
        } else {
            name.contains(word)
        }
    };
    let selected: Vec<_> = all
        .iter()
        .filter(|b| args.names.is_empty() || args.names.iter().any(|n| selects(n, b.name)))
        .collect();
    if selected.is_empty() {
        let names: Vec<_> = all.iter().map(|b| b.name).collect();
        anyhow::bail!(
            "no benchmark matches {:?}; available: {}",
            args.names,
            names.join(", ")
        );
    }
    if args.list {
        for b in selected {
            println!("{}\t{}", b.name, b.size);
        }
        return Ok(());
    }
    if !args.json {
        println!(
            "{:<32} {:<32} {:>7} {:>9} {:>11} {:>11} {:>11}",
            "name", "size", "threads", "simd", "median ms", "min ms", "max ms"
        );
    }
    for b in selected {
        let r = eval::bench::run(b, args.repeats.map(|n| n as usize));
        if args.json {
            println!("{}", serde_json::to_string(&r)?);
        } else {
            println!(
                "{:<32} {:<32} {:>7} {:>9} {:>11.3} {:>11.3} {:>11.3}",
                r.name, r.size, r.threads, r.simd, r.median_ms, r.min_ms, r.max_ms
            );
        }
    }
    Ok(())
}
