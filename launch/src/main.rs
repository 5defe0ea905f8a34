use clap::Parser;

fn main() {
    let args = proxima_launch::LaunchArgs::parse();
    std::process::exit(proxima_launch::run(args));
}
