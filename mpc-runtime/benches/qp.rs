//! Riccati vs. Clarabel timing: `cargo bench -p mpc-runtime --bench qp`.

fn main() {
    let samples = std::env::args().skip(1).find_map(|a| a.parse::<usize>().ok()).unwrap_or(2000);
    match mpc_runtime::qp::bench::report(samples) {
        Ok(table) => print!("{table}"),
        Err(e) => {
            eprintln!("benchmark failed: {e}");
            std::process::exit(1);
        }
    }
}
