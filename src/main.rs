//! The `darl` binary: parse the command line, run it, print one clear error on failure.
use clap::Parser;

fn main() {
    darl::nets::keep_freed_memory();
    let cli = darl::cli::Cli::parse();
    if let Err(e) = darl::cli::run(cli) {
        // 130: stopped by a signal with a checkpoint written (resumable), as shells report SIGINT.
        let interrupted = e
            .downcast_ref::<darl::train::TrainError>()
            .is_some_and(|t| matches!(t, darl::train::TrainError::Interrupted { .. }));
        // One paragraph: the error and its causes on one line each, no backtrace.
        eprintln!("darl: {}{e}", if interrupted { "" } else { "error: " });
        for cause in e.chain().skip(1) {
            eprintln!("  caused by: {cause}");
        }
        std::process::exit(if interrupted { 130 } else { 1 });
    }
}
