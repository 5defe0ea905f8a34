use clap::Parser;

fn main() {
    let args = proxima_launch::LaunchArgs::parse();
    // The run's files (run directory, checkpoints, metrics) are its user's alone, like its
    // shared memory.
    // SAFETY: umask only changes this process's file-creation mask.
    unsafe {
        libc::umask(0o077);
    }
    std::process::exit(proxima_launch::run(args));
}
