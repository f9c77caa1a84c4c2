//! `contactforge export --format parquet <shards...> <dir>`: the shards as Parquet datasets
//! that Hugging Face `datasets`, Ray Data, DuckDB and Polars open without glue (SCHEMA.md,
//! "Parquet export").
//!
//! One dataset per record kind (`<dir>/<kind>/<shard>.parquet`, one file per shard that holds
//! such records), one row per record, in shard order. Every metadata entry becomes a string
//! column and every tensor a column of its dtype: scalars as plain values, tensors whose shape
//! is the same in every record of the export as fixed-size lists, the others as lists; each
//! tensor column states its dtype and shape (`null` where it varies) in its Arrow field
//! metadata. `_shard` and `_record` say where a row came from. The shard metadata (recipe
//! hash, code version, seed, ...) is in each file's metadata.
//!
//! Columns are planned over every shard given, so all files of a kind share one schema (what
//! the readers need to treat a folder as one table). A file is written to a temporary name and
//! renamed; a file whose recorded source (the shard's SHA-256 and the column plan) matches is
//! kept, so an interrupted export resumes where it stopped. Same shards, same bytes.

use crate::input::python;
use anyhow::{bail, Context};
use contactforge_shards::tensors::dtype_size;
use contactforge_shards::{Layout, Record, ShardReader};
use contactforge_stages::py;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyList, PyTuple};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Rows per row group: a random read decodes one row group's pages of the columns it asks
/// for, so groups stay small (a rigid example is ~60 kB of tensors).
const ROW_GROUP_ROWS: usize = 64;

/// Bumped when the layout written for the same shards changes (part of every file's source).
const LAYOUT_VERSION: u32 = 1;

/// What one column holds, planned over every record of its kind.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
enum Plan {
    /// A metadata string.
    Meta,
    /// A tensor: its dtype and, per axis, its length where every record agrees; `present`
    /// counts the records that have it.
    Tensor { dtype: &'static str, shape: Vec<Option<usize>>, present: usize },
}

impl Plan {
    /// Fixed-size lists only where every record has the tensor, its shape never varies and
    /// it holds something (a null in a fixed-size list column does not survive a Parquet round
    /// trip in pyarrow, and Arrow has no fixed-size list of length 0).
    fn fixed(&self, records: usize) -> bool {
        matches!(self, Plan::Tensor { shape, present, .. }
            if *present == records && shape.iter().all(|d| d.is_some_and(|d| d > 0)))
    }
}

/// The columns of one record kind, by name, and how many records it has.
#[derive(Clone, Debug, Default, serde::Serialize)]
struct KindPlan {
    records: usize,
    columns: BTreeMap<String, Plan>,
}

fn plan_record(plans: &mut BTreeMap<String, KindPlan>, r: &Layout, at: &dyn Fn() -> String) -> anyhow::Result<()> {
    let Some(kind) = r.meta.get("kind") else { bail!("{}: a record without a kind", at()) };
    let kind_plan = plans.entry(kind.clone()).or_default();
    kind_plan.records += 1;
    let plan = &mut kind_plan.columns;
    for name in r.meta.keys() {
        match plan.get(name) {
            None => {
                plan.insert(name.clone(), Plan::Meta);
            }
            Some(Plan::Meta) => {}
            Some(Plan::Tensor { .. }) => bail!("{}: {name} is a metadata entry here and a tensor in another record", at()),
        }
    }
    for (name, t_dtype, t_shape, _) in &r.tensors {
        match plan.get_mut(name) {
            None => {
                plan.insert(name.clone(), Plan::Tensor { dtype: t_dtype, shape: t_shape.iter().map(|&d| Some(d)).collect(), present: 1 });
            }
            Some(Plan::Meta) => bail!("{}: {name} is a tensor here and a metadata entry in another record", at()),
            Some(Plan::Tensor { dtype, shape, present }) => {
                *present += 1;
                if dtype != t_dtype || shape.len() != t_shape.len() {
                    bail!("{}: tensor {name} is {t_dtype} {t_shape:?} here and {dtype} of rank {} elsewhere", at(), shape.len());
                }
                for (planned, &d) in shape.iter_mut().zip(t_shape) {
                    if *planned != Some(d) {
                        *planned = None;
                    }
                }
            }
        }
    }
    Ok(())
}

/// The column plan of every kind over all `shards`, from the record headers alone (no tensor
/// is copied), and each shard's SHA-256 (what its files record as their source).
fn plan(shards: &[PathBuf]) -> anyhow::Result<(BTreeMap<String, KindPlan>, Vec<String>)> {
    let mut plans = BTreeMap::new();
    let mut digests = Vec::with_capacity(shards.len());
    for shard in shards {
        let reader = ShardReader::open(shard)?;
        for i in 0..reader.len() {
            let at = || format!("{}: record {i}", shard.display());
            let layout = Layout::parse(&reader.payload(i)?).with_context(at)?;
            plan_record(&mut plans, &layout, &at)?;
        }
        let bytes = std::fs::read(shard).with_context(|| format!("cannot read {}", shard.display()))?;
        digests.push(format!("{:x}", Sha256::digest(&bytes)));
    }
    Ok((plans, digests))
}

/// One column's values for the rows of one file, as the Python writer takes them.
enum Values {
    Meta(Vec<Option<String>>),
    Tensor {
        dtype: &'static str,
        /// The planned shape (`None` where it varies), for the field metadata.
        shape: Vec<Option<usize>>,
        /// Little-endian elements of the present rows, in row order (absent rows of a
        /// fixed-size column are zero-filled, so every row has its slot).
        data: Vec<u8>,
        valid: Vec<bool>,
        /// Elements per row, for variable-length columns.
        lengths: Option<Vec<usize>>,
        /// Each row's shape, when more than one axis varies (the lengths do not tell it).
        shapes: Option<Vec<Vec<usize>>>,
    },
}

fn columns(plan: &KindPlan, rows: &[&Record]) -> Vec<(String, Values)> {
    plan.columns
        .iter()
        .map(|(name, p)| {
            let values = match p {
                Plan::Meta => Values::Meta(rows.iter().map(|r| r.meta.get(name).cloned()).collect()),
                Plan::Tensor { dtype, shape, .. } => {
                    let fixed = p.fixed(plan.records);
                    // Scalars are plain nullable values: every row has its slot.
                    let zero_filled = fixed || shape.is_empty();
                    let slot =
                        dtype_size(dtype).expect("planned from a parsed record") * shape.iter().map(|d| d.unwrap_or(0)).product::<usize>();
                    let mut data = Vec::new();
                    let mut valid = Vec::with_capacity(rows.len());
                    let mut lengths = Vec::with_capacity(rows.len());
                    let mut shapes = Vec::with_capacity(rows.len());
                    for r in rows {
                        match r.tensors.get(name) {
                            Some(t) => {
                                data.extend_from_slice(&t.data);
                                valid.push(true);
                                lengths.push(t.shape.iter().product());
                                shapes.push(t.shape.clone());
                            }
                            None => {
                                if zero_filled {
                                    data.resize(data.len() + slot, 0);
                                }
                                valid.push(false);
                                lengths.push(0);
                                shapes.push(Vec::new());
                            }
                        }
                    }
                    let varying = shape.iter().filter(|d| d.is_none()).count();
                    Values::Tensor {
                        dtype,
                        shape: shape.clone(),
                        data,
                        valid,
                        lengths: (!zero_filled).then_some(lengths),
                        shapes: (varying > 1).then_some(shapes),
                    }
                }
            };
            (name.clone(), values)
        })
        .collect()
}

fn python_module(py: Python<'_>) -> PyResult<Bound<'_, PyModule>> {
    static MODULE: OnceLock<Py<PyModule>> = OnceLock::new();
    py::module(py, &MODULE, include_str!("parquet.py"), c"contactforge_parquet")
}

fn to_python<'py>(py: Python<'py>, name: &str, v: &Values) -> PyResult<Bound<'py, PyAny>> {
    let shape_json = |shape: &[Option<usize>]| serde_json::to_string(shape).expect("a shape serializes");
    let item: Vec<Bound<'py, PyAny>> = match v {
        Values::Meta(values) => {
            vec![name.into_pyobject(py)?.into_any(), "meta".into_pyobject(py)?.into_any(), PyList::new(py, values)?.into_any()]
        }
        Values::Tensor { dtype, shape, data, valid, lengths, shapes } => vec![
            name.into_pyobject(py)?.into_any(),
            "tensor".into_pyobject(py)?.into_any(),
            dtype.into_pyobject(py)?.into_any(),
            shape_json(shape).into_pyobject(py)?.into_any(),
            PyBytes::new(py, data).into_any(),
            PyList::new(py, valid)?.into_any(),
            lengths.clone().into_pyobject(py)?.into_any(),
            shapes.clone().into_pyobject(py)?.into_any(),
        ],
    };
    Ok(PyTuple::new(py, item)?.into_any())
}

/// The source a file records: the shard's SHA-256 and the column plan of its kind.
fn source_of(shard_digest: &str, plan: &KindPlan) -> String {
    let layout = Sha256::digest(serde_json::to_vec(&(LAYOUT_VERSION, plan)).expect("a plan serializes"));
    format!("shard sha256 {shard_digest}, layout {layout:x}")
}

/// What an existing export file says it was written from, if it is a readable Parquet file.
fn recorded_source(path: &Path) -> Option<String> {
    if !path.exists() {
        return None;
    }
    py::with_helpers(|py, _| {
        python_module(py)?.getattr("recorded_source")?.call1((path.to_string_lossy().into_owned(),))?.extract::<Option<String>>()
    })
    .ok()
    .flatten()
}

fn write_file(path: &Path, cols: &[(String, Values)], file_meta: &BTreeMap<String, String>) -> anyhow::Result<()> {
    let dir = path.parent().expect("an export file has a folder");
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(format!(".tmp-{}", std::process::id()));
    let tmp = path.with_file_name(name);
    py::with_helpers(|py, _| {
        let list = PyList::empty(py);
        for (name, v) in cols {
            list.append(to_python(py, name, v)?)?;
        }
        python_module(py)?.getattr("write_table")?.call1((tmp.to_string_lossy().into_owned(), list, file_meta.clone(), ROW_GROUP_ROWS))?;
        Ok(())
    })
    .map_err(anyhow::Error::from)
    .with_context(|| format!("cannot write {}", path.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot rename into {}", path.display()))?;
    Ok(())
}

/// Exports `shards` into `dir`; returns (files written, files kept from an earlier export, rows).
pub fn export_parquet(shards: &[PathBuf], dir: &Path) -> anyhow::Result<(usize, usize, usize)> {
    python::init();
    let mut names = std::collections::BTreeSet::new();
    for s in shards {
        // One file per shard and kind, named after the shard: two shards of one name (from two
        // runs) would overwrite each other.
        let stem = s.file_stem().unwrap_or_default().to_string_lossy().into_owned();
        if !names.insert(stem.clone()) {
            bail!("two shards are named {stem} ({}): export each run into its own folder", s.display());
        }
    }
    let (plans, digests) = plan(shards)?;
    let (mut written, mut kept, mut rows_total) = (0, 0, 0);
    for (shard, digest) in shards.iter().zip(&digests) {
        let reader = ShardReader::open(shard)?;
        let shard_name = shard.file_name().unwrap_or_default().to_string_lossy().into_owned();
        // Records by kind, from their channels: a shard whose files are all current is not
        // decoded again.
        let mut by_kind: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
        for i in 0..reader.len() {
            let kind = reader.kind(i).with_context(|| format!("{}: record {i} is on no record channel", shard.display()))?;
            by_kind.entry(kind.name()).or_default().push(i);
        }
        let meta = reader.meta()?;
        for (kind, rows) in by_kind {
            let plan = plans.get(kind).with_context(|| format!("{}: {kind} records whose metadata names another kind", shard.display()))?;
            let path = dir.join(kind).join(format!("{}.parquet", shard.file_stem().unwrap_or_default().to_string_lossy()));
            let source = source_of(digest, plan);
            rows_total += rows.len();
            if recorded_source(&path).as_deref() == Some(source.as_str()) {
                kept += 1;
                continue;
            }
            let records = rows.iter().map(|&i| reader.record(i)).collect::<anyhow::Result<Vec<Record>>>()?;
            let only: Vec<&Record> = records.iter().collect();
            let mut cols = vec![
                ("_shard".to_string(), Values::Meta(vec![Some(shard_name.clone()); rows.len()])),
                (
                    "_record".to_string(),
                    Values::Tensor {
                        dtype: "U32",
                        shape: Vec::new(),
                        data: rows.iter().flat_map(|&i| (i as u32).to_le_bytes()).collect(),
                        valid: vec![true; rows.len()],
                        lengths: None,
                        shapes: None,
                    },
                ),
            ];
            cols.extend(columns(plan, &only));
            let mut file_meta: BTreeMap<String, String> =
                meta.entries.iter().map(|(k, v)| (format!("contactforge.shard.{k}"), v.clone())).collect();
            file_meta.insert("contactforge.kind".into(), kind.to_string());
            file_meta.insert("contactforge.shard".into(), shard_name.clone());
            file_meta.insert("contactforge.source".into(), source);
            write_file(&path, &cols, &file_meta)?;
            written += 1;
        }
    }
    Ok((written, kept, rows_total))
}
