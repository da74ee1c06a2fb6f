//! The robot's command parser, as the link calls it for a query on alice's command key.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = legi_protocol::command::parse_request(data, "r1", "alice");
});
