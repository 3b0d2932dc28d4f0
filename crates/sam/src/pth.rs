//! Writes a state dict as a PyTorch zip checkpoint, the format of `torch.save(state_dict, f)`
//! since PyTorch 1.6, so that the `.pth` loading path is tested without PyTorch: a zip archive
//! (stored, uncompressed) with `archive/data.pkl` (a protocol-2 pickle of an `OrderedDict`
//! mapping each name to `torch._utils._rebuild_tensor_v2(persistent_load(('storage',
//! torch.FloatStorage, key, 'cpu', numel)), 0, size, stride, False, OrderedDict())`),
//! one `archive/data/<key>` file of little-endian f32 per tensor, `archive/byteorder` and
//! `archive/version`, as PyTorch writes them (PyTorch also pads entries to 64-byte alignment,
//! which readers do not need). Only f32 contiguous tensors are written.

use crate::error::{Result, SamError};
use candle_core::{DType, Tensor};
use std::path::Path;

fn crc32(data: &[u8]) -> u32 {
    static TABLE: std::sync::OnceLock<[u32; 256]> = std::sync::OnceLock::new();
    let t = TABLE.get_or_init(|| {
        let mut t = [0u32; 256];
        for (i, e) in t.iter_mut().enumerate() {
            let mut c = i as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
            *e = c;
        }
        t
    });
    let mut c = !0u32;
    for &b in data {
        c = t[((c ^ b as u32) & 0xff) as usize] ^ (c >> 8);
    }
    !c
}

/// Minimal stored-only zip writer (no zip64: every entry and the archive below 4 GiB).
struct Zip {
    buf: Vec<u8>,
    central: Vec<u8>,
    n: u16,
}

impl Zip {
    fn add(&mut self, name: &str, data: &[u8]) -> Result<()> {
        if data.len() >= u32::MAX as usize || self.buf.len() >= u32::MAX as usize {
            return Err(SamError::InvalidParameter {
                name: "pth",
                reason: "entries above 4 GiB need zip64, which this writer does not do".into(),
            });
        }
        let crc = crc32(data);
        let off = self.buf.len() as u32;
        let nb = name.as_bytes();
        let common = |v: &mut Vec<u8>| {
            v.extend_from_slice(&20u16.to_le_bytes()); // version needed
            v.extend_from_slice(&0u16.to_le_bytes()); // flags
            v.extend_from_slice(&0u16.to_le_bytes()); // method: stored
            v.extend_from_slice(&0u16.to_le_bytes()); // time
            v.extend_from_slice(&0x21u16.to_le_bytes()); // date 1980-01-01
            v.extend_from_slice(&crc.to_le_bytes());
            v.extend_from_slice(&(data.len() as u32).to_le_bytes());
            v.extend_from_slice(&(data.len() as u32).to_le_bytes());
            v.extend_from_slice(&(nb.len() as u16).to_le_bytes());
            v.extend_from_slice(&0u16.to_le_bytes()); // extra length
        };
        self.buf.extend_from_slice(&0x0403_4b50u32.to_le_bytes());
        common(&mut self.buf);
        self.buf.extend_from_slice(nb);
        self.buf.extend_from_slice(data);
        self.central
            .extend_from_slice(&0x0201_4b50u32.to_le_bytes());
        self.central.extend_from_slice(&20u16.to_le_bytes()); // made by
        common(&mut self.central);
        self.central.extend_from_slice(&0u16.to_le_bytes()); // comment
        self.central.extend_from_slice(&0u16.to_le_bytes()); // disk
        self.central.extend_from_slice(&0u16.to_le_bytes()); // internal attributes
        self.central.extend_from_slice(&0u32.to_le_bytes()); // external attributes
        self.central.extend_from_slice(&off.to_le_bytes());
        self.central.extend_from_slice(nb);
        self.n += 1;
        Ok(())
    }
    fn finish(mut self) -> Vec<u8> {
        let cd_off = self.buf.len() as u32;
        let cd_len = self.central.len() as u32;
        self.buf.extend_from_slice(&self.central);
        self.buf.extend_from_slice(&0x0605_4b50u32.to_le_bytes());
        self.buf.extend_from_slice(&0u16.to_le_bytes());
        self.buf.extend_from_slice(&0u16.to_le_bytes());
        self.buf.extend_from_slice(&self.n.to_le_bytes());
        self.buf.extend_from_slice(&self.n.to_le_bytes());
        self.buf.extend_from_slice(&cd_len.to_le_bytes());
        self.buf.extend_from_slice(&cd_off.to_le_bytes());
        self.buf.extend_from_slice(&0u16.to_le_bytes());
        self.buf
    }
}

/// Protocol-2 pickle opcodes used below.
struct Pickle(Vec<u8>);

impl Pickle {
    fn op(&mut self, b: u8) {
        self.0.push(b);
    }
    fn global(&mut self, module: &str, name: &str) {
        self.0.push(b'c');
        self.0.extend_from_slice(module.as_bytes());
        self.0.push(b'\n');
        self.0.extend_from_slice(name.as_bytes());
        self.0.push(b'\n');
    }
    fn unicode(&mut self, s: &str) {
        self.0.push(b'X');
        self.0.extend_from_slice(&(s.len() as u32).to_le_bytes());
        self.0.extend_from_slice(s.as_bytes());
    }
    fn int(&mut self, v: usize) -> Result<()> {
        let v = i32::try_from(v).map_err(|_| SamError::InvalidParameter {
            name: "pth",
            reason: format!("{v} does not fit a pickle BININT"),
        })?;
        self.0.push(b'J');
        self.0.extend_from_slice(&v.to_le_bytes());
        Ok(())
    }
    fn tuple(&mut self, v: &[usize]) -> Result<()> {
        if v.is_empty() {
            self.op(b')');
            return Ok(());
        }
        self.op(b'(');
        for &x in v {
            self.int(x)?;
        }
        self.op(b't');
        Ok(())
    }
    fn ordered_dict(&mut self) {
        self.global("collections", "OrderedDict");
        self.op(b')');
        self.op(b'R');
    }
}

/// Writes `tensors` (converted to f32) as a PyTorch zip checkpoint at `path`, atomically
/// (temporary file, then rename).
pub fn write_state_dict(path: &Path, tensors: &[(String, Tensor)]) -> Result<()> {
    let mut p = Pickle(vec![0x80, 2]);
    p.ordered_dict();
    p.op(b'(');
    let mut zip = Zip {
        buf: Vec::new(),
        central: Vec::new(),
        n: 0,
    };
    let mut storages = Vec::with_capacity(tensors.len());
    for (i, (name, t)) in tensors.iter().enumerate() {
        let dims = t.dims().to_vec();
        let numel = t.elem_count();
        let mut stride = vec![1usize; dims.len()];
        for d in (0..dims.len().saturating_sub(1)).rev() {
            stride[d] = stride[d + 1] * dims[d + 1];
        }
        let key = i.to_string();
        p.unicode(name);
        p.global("torch._utils", "_rebuild_tensor_v2");
        p.op(b'(');
        p.op(b'(');
        p.unicode("storage");
        p.global("torch", "FloatStorage");
        p.unicode(&key);
        p.unicode("cpu");
        p.int(numel)?;
        p.op(b't');
        p.op(b'Q');
        p.int(0)?;
        p.tuple(&dims)?;
        p.tuple(&stride)?;
        p.op(0x89);
        p.ordered_dict();
        p.op(b't');
        p.op(b'R');
        let v = t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        storages.push((key, bytes));
    }
    p.op(b'u');
    p.op(b'.');
    zip.add("archive/data.pkl", &p.0)?;
    zip.add("archive/byteorder", b"little")?;
    for (key, bytes) in &storages {
        zip.add(&format!("archive/data/{key}"), bytes)?;
    }
    zip.add("archive/version", b"3\n")?;
    let bytes = zip.finish();
    write_atomic(path, &bytes)
}

/// Writes bytes to `path` through grainbreak_volume's atomic writer (synced, temp removed on
/// failure).
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    grainbreak_volume::atomic::write_atomic_io(path, |w| w.write_all(bytes))
        .map_err(|e| SamError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::crc32;

    #[test]
    fn crc32_check_value() {
        // The CRC-32/ISO-HDLC check value of "123456789".
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }
}
