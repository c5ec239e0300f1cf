//! Black-box tests of the `stickslip` binary over TCP: each test starts the
//! real server on port 0 with its own database (a temp SQLite file, or its
//! own PostgreSQL schema) and speaks HTTP to it. No blind sleeps: every wait
//! polls with a bounded timeout.

mod support;

mod auth;
mod chaos;
mod errors;
mod evaluate;
mod first_hour;
mod hardening;
mod idempotency;
mod jobs;
mod plots;
mod sweep;
mod walkthrough;
mod work_limits;
