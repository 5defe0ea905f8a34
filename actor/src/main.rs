fn main() {
    proxima_actor::cli::main(std::env::args_os());
}
