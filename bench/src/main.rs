use clap::Parser;

fn main() {
    let cli = proxima_bench::cli::Cli::parse();
    if let Err(e) = proxima_bench::run(cli) {
        eprintln!("proxima-bench: error: {e:#}");
        std::process::exit(1);
    }
}
