//! The `bench-wake` binary: a thin `main` over [`bench::main`].

fn main() -> anyhow::Result<()> {
    bench::main()
}
