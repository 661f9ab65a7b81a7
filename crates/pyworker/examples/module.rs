//! The extension module built as an example (see the crate's Cargo.toml): the library's own source.
#![allow(unsafe_code)]

#[path = "../src/lib.rs"]
mod module;
