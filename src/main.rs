//! `rop`: the multi-call binary. Every process and tool is a subcommand; see `rop --help`.

#![forbid(unsafe_code)]

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
