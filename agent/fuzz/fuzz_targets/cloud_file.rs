//! PCD (ascii, binary, binary_compressed) and PLY (ascii, binary either endianness) readers:
//! any bytes give a cloud or a typed error, never a panic.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = legi_perception::formats::parse_cloud(data);
});
