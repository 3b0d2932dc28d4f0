#![no_main]
//! Headerless raw volumes: the first 26 bytes choose the shape (3 x u64, any value), the type,
//! the byte order and the header offset (u8 scaled); the rest is the file.
use grainbreak_volume::io::{Endian, RawSpec, ReadOptions};
use grainbreak_volume::DType;
use libfuzzer_sys::fuzz_target;
#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    if data.len() < 26 {
        return;
    }
    let u = |i: usize| u64::from_le_bytes(data[i..i + 8].try_into().unwrap()) as usize;
    let shape = [u(0), u(8), u(16)];
    let dtype = [DType::U8, DType::U16, DType::U32, DType::F32][(data[24] % 4) as usize];
    let endian = if data[24] & 4 == 0 {
        Endian::Little
    } else {
        Endian::Big
    };
    let offset = match data[25] {
        255 => usize::MAX,
        k => k as usize,
    };
    let p = common::file("f.raw", &data[26..]);
    let o = ReadOptions {
        raw: Some(RawSpec {
            shape,
            dtype,
            endian,
            offset,
        }),
        voxel_size_m: Some([1e-5; 3]),
    };
    let _ = grainbreak_volume::read_volume(&p, &o);
});
