//! The `bench-wake` binary: a thin `main` over [`lab::bench_wake::main`].

fn main() -> anyhow::Result<()> {
    lab::bench_wake::main()
}
