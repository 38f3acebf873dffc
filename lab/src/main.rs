//! The `coordinator` binary: a thin `main` over [`lab::main_entry`].

fn main() -> std::process::ExitCode {
    lab::main_entry()
}
