//! Records as safetensors buffers: an 8-byte little-endian header length, a JSON header
//! (`{name: {dtype, shape, data_offsets}, "__metadata__": {key: value}}`, padded with spaces to a
//! multiple of 8 bytes), then the raw little-endian tensor bytes. Names are written sorted, so a
//! record always encodes to the same bytes.

use anyhow::{bail, Context};
use serde_json::{json, Map, Value};
use std::collections::BTreeMap;

#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    /// safetensors dtype name: F32, F64, U16, U32, I64, U8.
    pub dtype: &'static str,
    pub shape: Vec<usize>,
    pub data: Vec<u8>,
}

/// Bytes per element of a safetensors dtype (`None` for a dtype this format does not know).
pub fn dtype_size(dtype: &str) -> Option<usize> {
    Some(match dtype {
        "F64" | "I64" | "U64" => 8,
        "F32" | "I32" | "U32" => 4,
        "U16" | "I16" | "F16" => 2,
        "U8" | "I8" | "BOOL" => 1,
        _ => return None,
    })
}

fn static_dtype(dtype: &str) -> Option<&'static str> {
    ["F64", "I64", "U64", "F32", "I32", "U32", "U16", "I16", "F16", "U8", "I8", "BOOL"].into_iter().find(|d| *d == dtype)
}

impl Tensor {
    pub fn f32(shape: Vec<usize>, values: impl IntoIterator<Item = f32>) -> Tensor {
        Tensor { dtype: "F32", shape, data: values.into_iter().flat_map(f32::to_le_bytes).collect() }
    }
    pub fn f64(shape: Vec<usize>, values: impl IntoIterator<Item = f64>) -> Tensor {
        Tensor { dtype: "F64", shape, data: values.into_iter().flat_map(f64::to_le_bytes).collect() }
    }
    pub fn u32(shape: Vec<usize>, values: impl IntoIterator<Item = u32>) -> Tensor {
        Tensor { dtype: "U32", shape, data: values.into_iter().flat_map(u32::to_le_bytes).collect() }
    }
    pub fn u16(shape: Vec<usize>, values: impl IntoIterator<Item = u16>) -> Tensor {
        Tensor { dtype: "U16", shape, data: values.into_iter().flat_map(u16::to_le_bytes).collect() }
    }
    pub fn u8(shape: Vec<usize>, values: impl IntoIterator<Item = u8>) -> Tensor {
        Tensor { dtype: "U8", shape, data: values.into_iter().collect() }
    }
    pub fn as_u8(&self) -> anyhow::Result<Vec<u8>> {
        self.expect("U8")?;
        Ok(self.data.clone())
    }
    pub fn as_f32(&self) -> anyhow::Result<Vec<f32>> {
        self.expect("F32")?;
        Ok(self.data.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect())
    }
    pub fn as_f64(&self) -> anyhow::Result<Vec<f64>> {
        self.expect("F64")?;
        Ok(self.data.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect())
    }
    pub fn as_u32(&self) -> anyhow::Result<Vec<u32>> {
        self.expect("U32")?;
        Ok(self.data.chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect())
    }
    pub fn as_u16(&self) -> anyhow::Result<Vec<u16>> {
        self.expect("U16")?;
        Ok(self.data.chunks_exact(2).map(|c| u16::from_le_bytes(c.try_into().unwrap())).collect())
    }
    fn expect(&self, dtype: &str) -> anyhow::Result<()> {
        if self.dtype != dtype {
            bail!("tensor has dtype {}, expected {dtype}", self.dtype);
        }
        Ok(())
    }
}

/// A record: string metadata plus named tensors.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Record {
    pub meta: BTreeMap<String, String>,
    pub tensors: BTreeMap<String, Tensor>,
}

/// The safetensors header, read straight into typed entries (a generic JSON value tree costs
/// more than the rest of a random read).
struct Header {
    meta: BTreeMap<String, String>,
    tensors: Vec<(String, TensorHeader)>,
}

#[derive(serde::Deserialize)]
struct TensorHeader {
    dtype: String,
    shape: Vec<usize>,
    data_offsets: [usize; 2],
}

impl<'de> serde::Deserialize<'de> for Header {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Header, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Header;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a safetensors header")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(self, mut map: A) -> Result<Header, A::Error> {
                let mut h = Header { meta: BTreeMap::new(), tensors: Vec::new() };
                while let Some(key) = map.next_key::<String>()? {
                    if key == "__metadata__" {
                        h.meta = map.next_value()?;
                    } else {
                        h.tensors.push((key, map.next_value()?));
                    }
                }
                // Name order, as the writer sorts them (JSON object order is not guaranteed).
                h.tensors.sort_by(|a, b| a.0.cmp(&b.0));
                Ok(h)
            }
        }
        d.deserialize_map(V)
    }
}

/// Where each tensor of an encoded record lies, without copying any data: what readers that
/// hand the payload on whole (the Python package) need.
pub struct Layout {
    pub meta: BTreeMap<String, String>,
    /// (name, dtype, shape, byte range in the payload), in name order.
    pub tensors: Vec<(String, &'static str, Vec<usize>, std::ops::Range<usize>)>,
}

impl Layout {
    pub fn parse(bytes: &[u8]) -> anyhow::Result<Layout> {
        if bytes.len() < 8 {
            bail!("record is {} bytes, shorter than its header length", bytes.len());
        }
        let n = usize::try_from(u64::from_le_bytes(bytes[..8].try_into().unwrap())).ok().filter(|&n| n <= bytes.len() - 8);
        let n = n.context("record header runs past its end")?;
        let body_len = bytes.len() - 8 - n;
        let header: Header = serde_json::from_slice(&bytes[8..8 + n]).context("record header is not JSON")?;
        let mut layout = Layout { meta: header.meta, tensors: Vec::with_capacity(header.tensors.len()) };
        for (name, t) in header.tensors {
            let dtype = static_dtype(&t.dtype).with_context(|| format!("tensor {name}: bad dtype {}", t.dtype))?;
            let [a, b] = t.data_offsets;
            if a > b || b > body_len {
                bail!("tensor {name}: offsets outside the record");
            }
            let bytes = t.shape.iter().try_fold(dtype_size(dtype).unwrap(), |acc, &d| acc.checked_mul(d));
            if bytes != Some(b - a) {
                bail!("tensor {name}: shape {:?} does not match {} bytes", t.shape, b - a);
            }
            layout.tensors.push((name, dtype, t.shape, 8 + n + a..8 + n + b));
        }
        Ok(layout)
    }
}

impl Record {
    pub fn encode(&self) -> Vec<u8> {
        let mut header = Map::new();
        let mut offset = 0usize;
        for (name, t) in &self.tensors {
            header.insert(name.clone(), json!({"dtype": t.dtype, "shape": t.shape, "data_offsets": [offset, offset + t.data.len()]}));
            offset += t.data.len();
        }
        if !self.meta.is_empty() {
            header.insert("__metadata__".into(), json!(self.meta));
        }
        let mut text = serde_json::to_vec(&Value::Object(header)).expect("json");
        while !(8 + text.len()).is_multiple_of(8) {
            text.push(b' ');
        }
        let mut out = Vec::with_capacity(8 + text.len() + offset);
        out.extend_from_slice(&(text.len() as u64).to_le_bytes());
        out.extend_from_slice(&text);
        for t in self.tensors.values() {
            out.extend_from_slice(&t.data);
        }
        out
    }

    pub fn decode(bytes: &[u8]) -> anyhow::Result<Record> {
        let layout = Layout::parse(bytes)?;
        let mut record = Record { meta: layout.meta, tensors: BTreeMap::new() };
        for (name, dtype, shape, range) in layout.tensors {
            record.tensors.insert(name, Tensor { dtype, shape, data: bytes[range].to_vec() });
        }
        Ok(record)
    }

    /// A record with these metadata entries (`kind`, ids, seed, ...) and no tensors yet.
    pub fn with_meta<'a>(entries: impl IntoIterator<Item = (&'a str, String)>) -> Record {
        Record { meta: entries.into_iter().map(|(k, v)| (k.to_string(), v)).collect(), tensors: BTreeMap::new() }
    }
    pub fn put(&mut self, name: &str, t: Tensor) {
        self.tensors.insert(name.into(), t);
    }
    /// A scalar F64 tensor (what [`f64_scalar`](Self::f64_scalar) reads).
    pub fn put_f64(&mut self, name: &str, v: f64) {
        self.put(name, Tensor::f64(vec![], [v]));
    }
    pub fn put_u32(&mut self, name: &str, v: u32) {
        self.put(name, Tensor::u32(vec![], [v]));
    }
    /// A U8 scalar flag (what [`flag`](Self::flag) reads).
    pub fn put_flag(&mut self, name: &str, v: bool) {
        self.put(name, Tensor::u8(vec![], [u8::from(v)]));
    }
    /// Rows of three F32 (points, normals, motions) as an [n, 3] tensor.
    pub fn put_rows(&mut self, name: &str, v: &[[f32; 3]]) {
        self.put(name, Tensor::f32(vec![v.len(), 3], v.iter().flatten().copied()));
    }
    /// Rows of three F64 (contact points, forces) as an [n, 3] tensor.
    pub fn put_rows_f64(&mut self, name: &str, v: &[[f64; 3]]) {
        self.put(name, Tensor::f64(vec![v.len(), 3], v.iter().flatten().copied()));
    }

    pub fn tensor(&self, name: &str) -> anyhow::Result<&Tensor> {
        self.tensors.get(name).with_context(|| format!("record has no tensor {name:?}"))
    }
    pub fn text(&self, key: &str) -> anyhow::Result<&str> {
        self.meta.get(key).map(String::as_str).with_context(|| format!("record has no metadata {key:?}"))
    }
    /// The single value of a scalar F64 tensor.
    pub fn f64_scalar(&self, name: &str) -> anyhow::Result<f64> {
        self.tensor(name)?.as_f64()?.first().copied().with_context(|| format!("{name} is empty"))
    }
    pub fn u32_scalar(&self, name: &str) -> anyhow::Result<u32> {
        self.tensor(name)?.as_u32()?.first().copied().with_context(|| format!("{name} is empty"))
    }
    /// A U8 scalar read as a flag (nonzero = true).
    pub fn flag(&self, name: &str) -> anyhow::Result<bool> {
        Ok(self.tensor(name)?.as_u8()?.first().copied().unwrap_or(0) != 0)
    }
    /// An F64 tensor of exactly `N` values.
    pub fn f64_array<const N: usize>(&self, name: &str) -> anyhow::Result<[f64; N]> {
        self.tensor(name)?.as_f64()?.try_into().map_err(|_| anyhow::anyhow!("{name} must have {N} values"))
    }
}

/// `to - from` per point (a target cloud's motion).
pub(crate) fn displacements(from: &[[f32; 3]], to: &[[f32; 3]]) -> Vec<[f32; 3]> {
    from.iter().zip(to).map(|(a, b)| [b[0] - a[0], b[1] - a[1], b[2] - a[2]]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_exact() {
        let mut r = Record::default();
        r.meta.insert("object_id".into(), "box-000".into());
        r.tensors.insert("points".into(), Tensor::f32(vec![2, 3], [1.0, 2.0, 3.0, 4.0, 5.0, f32::MIN_POSITIVE]));
        r.tensors.insert("ids".into(), Tensor::u16(vec![3], [1, 2, 3]));
        let bytes = r.encode();
        assert_eq!(bytes.len() % 2, 0);
        assert_eq!(Record::decode(&bytes).unwrap(), r);
        assert_eq!(r.encode(), bytes);
    }
}
