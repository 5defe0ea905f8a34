use clap::Parser;

fn main() {
    let args = proxima_sweep::SweepArgs::parse();
    std::process::exit(proxima_sweep::run(args));
}
