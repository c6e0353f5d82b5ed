//! vortex-gym environments served over Eclipse Zenoh.
//!
//! * [`protocol`]: protocol v1 (key expressions, messages, array encoding); the normative
//!   text is `docs/protocol.md`.
//! * [`server`]: the server hosting `env_core::batch::Batch`es (binary `env_server serve`).
//! * [`client`]: the Rust client, [`client::RemoteBatch`].
//! * [`cli`]: the `serve` command line (the binary's and the Python bindings').

pub mod cli;
pub mod client;
pub mod protocol;
pub mod server;
