use clap::Parser;

fn main() {
    let args = match proxima_sweep::SweepArgs::try_parse() {
        Ok(a) => a,
        Err(e) if !e.use_stderr() => e.exit(), // --help, --version
        Err(e) => {
            // Bad input is one line, like every other refusal of sweep.
            eprintln!("sweep: {}", proxima_sweep::spec::one_line_clap_error(&e));
            std::process::exit(proxima_sweep::exit_code::USAGE);
        }
    };
    std::process::exit(proxima_sweep::run(args));
}
