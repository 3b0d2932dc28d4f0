#![no_main]
//! The TOML configurations: crusher parameters (`crush --params`) and study.toml. Either
//! parses and validates or is an error; never a panic.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(p) = grainbreak_dem::model::params::Params::from_toml(text) {
        // What parses round-trips.
        let again = grainbreak_dem::model::params::Params::from_toml(&p.to_toml());
        assert!(again.is_ok(), "written parameters do not parse back");
    }
    if let Ok(c) = grainbreak_study::config::StudyConfig::from_toml(text) {
        let _ = c.validate();
    }
});
