//! The `agent` binary: a thin `main` over [`agent::main_entry`].

fn main() -> std::process::ExitCode {
    agent::main_entry()
}
