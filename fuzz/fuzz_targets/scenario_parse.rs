//! Scenario parsing: any bytes, as TOML and as JSON text. The parser must never panic, and
//! a scenario it accepts must round-trip through its canonical JSON and TOML text.
#![no_main]

use fvsa_env::Scenario;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    for parsed in [Scenario::from_toml_str(text), Scenario::from_json_str(text)] {
        if let Ok(s) = parsed {
            let v = s.to_value();
            let json = Scenario::from_json_str(&v.to_json_string()).expect("JSON round trip");
            assert_eq!(json, s);
            let toml = Scenario::from_toml_str(&v.to_toml_string()).expect("TOML round trip");
            assert_eq!(toml, s);
        }
    }
});
