//! `rop`: the multi-call binary. Every process and tool is a subcommand; see `rop --help`.

fn main() -> std::process::ExitCode {
    rop_services::cli::main()
}
