//! `contactforge._native`: the shard reader for Python. Decoding (zstd, safetensors parsing)
//! runs with the GIL released; each tensor crosses into Python once, as a `bytes` object that
//! numpy wraps without copying (`numpy.frombuffer`, done in the Python layer).

use contactforge_shards::{Kind, Layout, ShardReader};
use pyo3::exceptions::{PyIndexError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use std::collections::BTreeMap;
use std::path::PathBuf;

fn err(e: anyhow::Error) -> PyErr {
    PyValueError::new_err(format!("{e:#}"))
}

/// One shard file, opened for random access (memory-mapped).
#[pyclass(frozen)]
struct Shard {
    reader: ShardReader,
    #[pyo3(get)]
    path: String,
}

#[pymethods]
impl Shard {
    #[new]
    fn new(path: PathBuf) -> PyResult<Shard> {
        let reader = ShardReader::open(&path).map_err(err)?;
        Ok(Shard { reader, path: path.to_string_lossy().into_owned() })
    }

    fn __len__(&self) -> usize {
        self.reader.len()
    }

    /// The shard's metadata record (recipe hash, counts, first global index, ...).
    fn metadata(&self) -> PyResult<BTreeMap<String, String>> {
        Ok(self.reader.meta().map_err(err)?.entries)
    }

    /// Record kinds in shard order, read from the channels (nothing is decoded).
    fn kinds(&self) -> Vec<&'static str> {
        (0..self.reader.len()).map(|i| self.reader.kind(i).map_or("", Kind::name)).collect()
    }

    /// MCAP log time of record `i` (its index in the shard).
    fn log_time(&self, i: usize) -> PyResult<u64> {
        self.reader.log_time(i).ok_or_else(|| PyIndexError::new_err(format!("record {i} out of range ({} records)", self.reader.len())))
    }

    /// Record `i` as (metadata, chunk bytes, [(name, dtype, shape, begin, end)]): the record's
    /// decompressed chunk is the one buffer, and every tensor is a range of it.
    #[allow(clippy::type_complexity)]
    fn record<'py>(&self, py: Python<'py>, i: usize) -> PyResult<(BTreeMap<String, String>, Bound<'py, PyBytes>, Vec<(String, &'static str, Vec<usize>, usize, usize)>)> {
        if i >= self.reader.len() {
            return Err(PyIndexError::new_err(format!("record {i} out of range ({} records)", self.reader.len())));
        }
        // The record's chunk is decompressed straight into a new `bytes` object, without the
        // GIL; every tensor is then a range of it (offsets from the chunk's start).
        let size = self.reader.chunk_len(i).map_err(err)?;
        let mut parsed: Option<(std::ops::Range<usize>, Layout)> = None;
        let bytes = PyBytes::new_with(py, size, |buf| {
            parsed = Some(
                py.detach(|| -> anyhow::Result<(std::ops::Range<usize>, Layout)> {
                    let range = self.reader.payload_into(i, buf)?;
                    let layout = Layout::parse(&buf[range.clone()])?;
                    Ok((range, layout))
                })
                .map_err(err)?,
            );
            Ok(())
        })?;
        let (range, layout) = parsed.expect("new_with ran its initializer");
        let tensors = layout.tensors.into_iter().map(|(name, dtype, shape, r)| (name, dtype, shape, range.start + r.start, range.start + r.end)).collect();
        Ok((layout.meta, bytes, tensors))
    }

    /// Several records' tensors stacked: {name: (dtype, [n, *shape], bytes)}, for the `names`
    /// given (default: every tensor of the first record). All records must agree on each
    /// tensor's dtype and shape.
    #[pyo3(signature = (indices, names=None))]
    fn stack<'py>(&self, py: Python<'py>, indices: Vec<usize>, names: Option<Vec<String>>) -> PyResult<Bound<'py, PyDict>> {
        let stacked = py.detach(|| -> anyhow::Result<Vec<(String, &'static str, Vec<usize>, Vec<u8>)>> {
            let mut out: Vec<(String, &'static str, Vec<usize>, Vec<u8>)> = Vec::new();
            for (k, &i) in indices.iter().enumerate() {
                anyhow::ensure!(i < self.reader.len(), "record {i} out of range ({} records)", self.reader.len());
                let record = self.reader.record(i)?;
                if k == 0 {
                    let wanted = names.clone().unwrap_or_else(|| record.tensors.keys().cloned().collect());
                    for name in wanted {
                        let t = record.tensors.get(&name).ok_or_else(|| anyhow::anyhow!("record {i} has no tensor {name:?}"))?;
                        let mut shape = vec![indices.len()];
                        shape.extend(&t.shape);
                        out.push((name, t.dtype, shape, Vec::with_capacity(t.data.len() * indices.len())));
                    }
                }
                for (name, dtype, shape, data) in out.iter_mut() {
                    let t = record.tensors.get(name.as_str()).ok_or_else(|| anyhow::anyhow!("record {i} has no tensor {name:?}"))?;
                    anyhow::ensure!(t.dtype == *dtype && t.shape[..] == shape[1..], "tensor {name:?} of record {i} is {} {:?}, not {dtype} {:?}: records of different kinds or sizes cannot be stacked", t.dtype, t.shape, &shape[1..]);
                    data.extend_from_slice(&t.data);
                }
            }
            Ok(out)
        })
        .map_err(err)?;
        let out = PyDict::new(py);
        for (name, dtype, shape, data) in stacked {
            out.set_item(name, (dtype, shape, PyBytes::new(py, &data)))?;
        }
        Ok(out)
    }
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Shard>()?;
    // The package's version (the wheel's, from Cargo.toml through maturin) and the version of
    // the shard schema it reads.
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("SCHEMA_VERSION", contactforge_shards::SCHEMA_VERSION)?;
    Ok(())
}
