//! gridtrace-cli: the layer over the renderer (`gridtrace`) that the `gridtrace` command
//! needs and an embedder does not: the benchmark sweeps and Embree beside them ([`bench`],
//! [`embree`] with the `embree` feature), their plots ([`plot`]) and image comparison
//! ([`metrics`]: RMSE, PSNR, FLIP). The command itself is `src/main.rs`.
#![deny(missing_docs)]

pub mod bench;
#[cfg(feature = "embree")]
pub mod embree;
pub mod metrics;
pub mod plot;
