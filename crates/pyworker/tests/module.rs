//! The extension module `cargo test --workspace` builds beside this test (the Python worker's tests,
//! `tests/python_worker.rs` and `python/tests`, load it): a module Python can import exports its
//! `PyInit__core` and leaves Python's own symbols to the interpreter that loads it.

use std::path::PathBuf;
use std::process::Command;

fn module() -> PathBuf {
    // target/debug/deps/module-… → target/debug/examples/lib_core.so
    let exe = std::env::current_exe().unwrap();
    exe.parent().and_then(|deps| deps.parent()).unwrap().join("examples/lib_core.so")
}

#[test]
fn the_built_module_exports_its_init_and_links_no_libpython() {
    let module = module();
    let symbols = Command::new("nm").args(["-D", "--defined-only"]).arg(&module).output().unwrap();
    let symbols = String::from_utf8_lossy(&symbols.stdout);
    assert!(symbols.lines().any(|l| l.ends_with(" PyInit__core")), "no PyInit__core in {}", module.display());
    let needed = Command::new("ldd").arg(&module).output().unwrap();
    let needed = String::from_utf8_lossy(&needed.stdout);
    assert!(!needed.contains("libpython"), "the module links libpython itself:\n{needed}");
}
