fn main() -> std::process::ExitCode {
    gesturegen::cli::main()
}
