//! The `coordinator` binary: a thin `main` over [`coordinator::main_entry`].

fn main() -> std::process::ExitCode {
    coordinator::main_entry()
}
