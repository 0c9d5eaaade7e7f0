//! Riccati vs. Clarabel timing: `cargo bench -p ocp-core --bench qp`.

fn main() {
    let samples = std::env::args().skip(1).find_map(|a| a.parse::<usize>().ok()).unwrap_or(2000);
    match ocp_core::qp::bench::report(samples) {
        Ok(table) => print!("{table}"),
        Err(e) => {
            eprintln!("benchmark failed: {e}");
            std::process::exit(1);
        }
    }
}
