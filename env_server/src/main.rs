//! vortex-gym environment server (placeholder: the Zenoh server comes with its issue).

fn main() {
    eprintln!("env_server: not implemented yet (see the server issue)");
    std::process::exit(2);
}
