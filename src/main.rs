//! The `granmpi` command: clap, then `app::run`.

use std::path::PathBuf;

use clap::{Parser, Subcommand};
use granmpi::app::{self, Command, Options};

#[derive(Parser)]
#[command(
    name = "granmpi",
    version,
    about = "Discrete-element simulation of dry and wet granular packings, distributed over MPI",
    args_conflicts_with_subcommands = true,
    after_help = "Examples:\n  granmpi inputs/quick/s5.in                 run a small sample on one rank\n  mpirun.mpich -np 1 granmpi inputs/s5.in    run the paper-size S5 sample\n  granmpi check inputs/s5.in                 validate, print dt, tc, stiffness level, N\n  granmpi analyze results/s7/final.h5        force pdfs, stresses, percolation: report + figures\n  granmpi --threads 2 --out /tmp/r inputs/s4.in\n\nExit codes: 0 done, 2 bad input, 3 run failed (state kept in last_good.h5), 4 output error, 5 stopped by a signal (checkpoint written: continue with --restart)."
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Sub>,
    /// Input file (.in, TOML) to run.
    input: Option<PathBuf>,
    /// Output directory [default: results/<input stem>/].
    #[arg(long, global = true)]
    out: Option<PathBuf>,
    /// Rayon threads per MPI rank.
    #[arg(long, default_value_t = 1, global = true)]
    threads: usize,
    /// Continue the run from this checkpoint (with `check`: say what it holds).
    #[arg(long, global = true, value_name = "FILE")]
    restart: Option<std::path::PathBuf>,
}

#[derive(Subcommand)]
enum Sub {
    /// Validate an input and print the resolved parameters, without running.
    Check {
        /// Input file.
        input: PathBuf,
    },
    /// Statistics of result files: force pdfs and fits, coordination, particle stresses,
    /// bi-percolation, anisotropy; writes report.md, summary.json, CSV tables and figures.
    Analyze {
        /// State files (final.h5, stage-k.h5); several are overlaid in the figures.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Labels of the files in tables and legends, comma-separated (one per file).
        #[arg(long, value_delimiter = ',')]
        labels: Option<Vec<String>>,
    },
}

fn main() {
    let cli = Cli::parse();
    let (command, input) = match (cli.command, cli.input) {
        (Some(Sub::Analyze { files, labels }), _) => {
            std::process::exit(app::analyze(granmpi::analysis::report::Request {
                files,
                labels,
                out: cli.out,
            }))
        }
        (Some(Sub::Check { input }), _) => (Command::Check, input),
        (None, Some(input)) => (Command::Run, input),
        (None, None) => {
            eprintln!("granmpi: error: no input file given (see granmpi --help)");
            std::process::exit(2);
        }
    };
    let code = app::run(Options {
        command,
        input,
        out: cli.out,
        threads: cli.threads,
        restart: cli.restart,
    });
    std::process::exit(code);
}
