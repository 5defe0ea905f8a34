fn main() {
    proxima_learner::cli::main(std::env::args_os());
}
