//! The heavy tests need programs a plain `cargo test` machine may lack: a
//! real browser (Chromium and ChromeDriver) or Python with the independent
//! peers of `tests/requirements.txt` (pymavlink, eclipse-zenoh, mcap,
//! prometheus-client, jsonschema). Without them such a test prints
//! `skipped TEST: needs ...`, naming what is missing and how to install it,
//! and passes. `tests/run` installs everything and sets
//! [`REQUIRE_ALL_ENV`], which turns a missing piece into a failure, so the
//! full run never skips silently.

use std::path::Path;
use std::process::{Command, Stdio};

/// Set (to anything but `0`) to make a missing prerequisite fail the test
/// instead of skipping it.
pub const REQUIRE_ALL_ENV: &str = "KEEPSIGHT_TEST_REQUIRE_ALL";

/// The headless browser the dashboard tests drive.
pub const CHROMIUM: &str = "/usr/bin/chromium";
/// Its WebDriver.
pub const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

/// What is missing to run Python with `modules` (import names), or `None`.
pub fn missing_python(modules: &[&str]) -> Option<String> {
    let code = format!(
        "import sys{}",
        modules.iter().map(|m| format!(", {m}")).collect::<String>()
    );
    match Command::new("python3")
        .args(["-c", &code])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
    {
        Err(_) => Some("python3 (not found on PATH)".to_owned()),
        Ok(s) if !s.success() => Some(format!(
            "the Python modules {} (python3 -m pip install -r tests/requirements.txt)",
            modules.join(", ")
        )),
        Ok(_) => None,
    }
}

/// What is missing to drive the browser, or `None`.
pub fn missing_browser() -> Option<String> {
    let mut missing = Vec::new();
    if !Path::new(CHROMIUM).exists() {
        missing.push(format!("{CHROMIUM} (apt-get install -y chromium)"));
    }
    if !Path::new(CHROMEDRIVER).exists() {
        missing.push(format!("{CHROMEDRIVER} (apt-get install -y chromium-driver)"));
    }
    (!missing.is_empty()).then(|| missing.join(" and "))
}

/// True (after printing why) when `test` must be skipped for `missing`;
/// panics instead when [`REQUIRE_ALL_ENV`] is set.
pub fn skip(test: &str, missing: Option<String>) -> bool {
    let Some(what) = missing else {
        return false;
    };
    let required = std::env::var_os(REQUIRE_ALL_ENV).is_some_and(|v| v != "0");
    assert!(!required, "{test} needs {what} ({REQUIRE_ALL_ENV} is set)");
    eprintln!("skipped {test}: needs {what}");
    true
}

/// [`skip`] unless Python with `modules` is there.
pub fn without_python(test: &str, modules: &[&str]) -> bool {
    skip(test, missing_python(modules))
}

/// [`skip`] unless the browser is there.
pub fn without_browser(test: &str) -> bool {
    skip(test, missing_browser())
}

#[test]
fn a_missing_module_is_named_and_a_present_one_is_not() {
    // `sys` is always there when python3 is; a module that cannot exist is
    // named in the reason.
    match missing_python(&["keepsight_no_such_module"]) {
        Some(why) => assert!(
            why.contains("python3") || why.contains("keepsight_no_such_module"),
            "{why}"
        ),
        None => panic!("a module that does not exist was found"),
    }
    if Command::new("python3").arg("--version").output().is_ok() {
        assert_eq!(missing_python(&[]), None);
    }
}
