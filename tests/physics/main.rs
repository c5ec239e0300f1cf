//! Integration tests of `identify` against the behaviour the dissertation
//! reports (SPEC §4), one module per topic. Tolerances come from the
//! physics (quantization, integration error, alpha), each justified where
//! it is used.

mod common;
mod compensation;
mod events;
mod iteration_maps;
mod noise;
mod pd;
mod pid_time_response;
