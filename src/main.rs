//! The `darl` binary: parse the command line, run it, print one clear error on failure.
use clap::Parser;

fn main() {
    let cli = darl::cli::Cli::parse();
    if let Err(e) = darl::cli::run(cli) {
        // One paragraph: the error and its causes on one line each, no backtrace.
        eprintln!("darl: error: {e}");
        for cause in e.chain().skip(1) {
            eprintln!("  caused by: {cause}");
        }
        std::process::exit(1);
    }
}
