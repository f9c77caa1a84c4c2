//! How a record's fields are stored, declared once per record with [`record!`](crate::record).
//!
//! Each field names a *codec*: a zero-sized type that writes the field's value into a
//! [`Record`] (metadata string or tensor), reads it back, and describes what it writes
//! ([`FieldSchema`]), which is what the SCHEMA.md test compares against. The codec, not the
//! Rust type, decides the storage: a `u32` is a metadata string with [`Text`] and a `U32 []`
//! tensor with [`Scalar`].

use crate::tensors::{Record, Tensor};
use anyhow::{bail, Context};
use std::fmt::Display;
use std::str::FromStr;

/// Where a field lives in the safetensors payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Storage {
    /// A `__metadata__` string.
    Meta,
    /// A tensor of this dtype and rank.
    Tensor { dtype: &'static str, rank: usize },
}

/// One stored entry of a record kind, as SCHEMA.md documents it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldSchema {
    /// Metadata key or tensor name (a pattern such as `mesh_file:<filename>` for a family).
    pub name: String,
    pub storage: Storage,
    /// Written only by some records (articulated objects, force closure, ...).
    pub optional: bool,
}

impl FieldSchema {
    pub fn meta(name: &str) -> FieldSchema {
        FieldSchema { name: name.into(), storage: Storage::Meta, optional: false }
    }
    pub fn tensor(name: &str, dtype: &'static str, rank: usize) -> FieldSchema {
        FieldSchema { name: name.into(), storage: Storage::Tensor { dtype, rank }, optional: false }
    }
}

/// A field codec for values of type `T`.
pub trait Codec<T> {
    fn put(value: &T, r: &mut Record, name: &str);
    fn get(r: &Record, name: &str) -> anyhow::Result<T>;
    fn schema(name: &str) -> Vec<FieldSchema>;
}

/// A group of fields encoded together: a whole record, or a part of one that is present or
/// absent as a unit ([`Nested`]). [`record!`](crate::record) implements it.
pub trait Fields: Sized {
    /// The entry whose presence tells that the group was written.
    const FIRST: &'static str;
    fn put_fields(&self, r: &mut Record);
    fn get_fields(r: &Record) -> anyhow::Result<Self>;
    fn fields_schema() -> Vec<FieldSchema>;
}

/// Tensor element types.
pub trait Elem: Copy {
    const DTYPE: &'static str;
    fn tensor(shape: Vec<usize>, values: impl IntoIterator<Item = Self>) -> Tensor;
    fn values(t: &Tensor) -> anyhow::Result<Vec<Self>>;
}

macro_rules! elem {
    ($t:ty, $dtype:literal, $make:ident, $read:ident) => {
        impl Elem for $t {
            const DTYPE: &'static str = $dtype;
            fn tensor(shape: Vec<usize>, values: impl IntoIterator<Item = Self>) -> Tensor {
                Tensor::$make(shape, values)
            }
            fn values(t: &Tensor) -> anyhow::Result<Vec<Self>> {
                t.$read()
            }
        }
    };
}
elem!(f64, "F64", f64, as_f64);
elem!(f32, "F32", f32, as_f32);
elem!(u32, "U32", u32, as_u32);
elem!(u16, "U16", u16, as_u16);
elem!(u8, "U8", u8, as_u8);

fn meta<'a>(r: &'a Record, name: &str) -> anyhow::Result<&'a str> {
    r.text(name)
}

fn tensor_values<E: Elem>(r: &Record, name: &str) -> anyhow::Result<Vec<E>> {
    E::values(r.tensor(name)?).with_context(|| format!("tensor {name:?}"))
}

/// A metadata string through `Display` / `FromStr` (ids, sources, decimal indices and seeds).
pub struct Text;
impl<T: Display + FromStr> Codec<T> for Text
where
    T::Err: Display,
{
    fn put(value: &T, r: &mut Record, name: &str) {
        r.meta.insert(name.into(), value.to_string());
    }
    fn get(r: &Record, name: &str) -> anyhow::Result<T> {
        meta(r, name)?.parse().map_err(|e| anyhow::anyhow!("metadata {name:?}: {e}"))
    }
    fn schema(name: &str) -> Vec<FieldSchema> {
        vec![FieldSchema::meta(name)]
    }
}

/// A comma-separated list of names in one metadata string (empty entries are dropped).
pub struct Csv;
impl Codec<Vec<String>> for Csv {
    fn put(value: &Vec<String>, r: &mut Record, name: &str) {
        r.meta.insert(name.into(), value.join(","));
    }
    fn get(r: &Record, name: &str) -> anyhow::Result<Vec<String>> {
        Ok(meta(r, name)?.split(',').filter(|s| !s.is_empty()).map(str::to_string).collect())
    }
    fn schema(name: &str) -> Vec<FieldSchema> {
        vec![FieldSchema::meta(name)]
    }
}

/// A rank-0 tensor.
pub struct Scalar;
impl<E: Elem> Codec<E> for Scalar {
    fn put(value: &E, r: &mut Record, name: &str) {
        r.put(name, E::tensor(vec![], [*value]));
    }
    fn get(r: &Record, name: &str) -> anyhow::Result<E> {
        tensor_values::<E>(r, name)?.first().copied().with_context(|| format!("tensor {name:?} is empty"))
    }
    fn schema(name: &str) -> Vec<FieldSchema> {
        vec![FieldSchema::tensor(name, E::DTYPE, 0)]
    }
}

/// A flag as a rank-0 U8 tensor (nonzero reads as true).
pub struct Flag;
impl Codec<bool> for Flag {
    fn put(value: &bool, r: &mut Record, name: &str) {
        r.put(name, Tensor::u8(vec![], [u8::from(*value)]));
    }
    fn get(r: &Record, name: &str) -> anyhow::Result<bool> {
        Ok(tensor_values::<u8>(r, name)?.first().copied().unwrap_or(0) != 0)
    }
    fn schema(name: &str) -> Vec<FieldSchema> {
        vec![FieldSchema::tensor(name, "U8", 0)]
    }
}

/// A fixed-length vector `[N]` (a pose, a wrench, an axis).
pub struct Array;
impl<E: Elem, const N: usize> Codec<[E; N]> for Array {
    fn put(value: &[E; N], r: &mut Record, name: &str) {
        r.put(name, E::tensor(vec![N], *value));
    }
    fn get(r: &Record, name: &str) -> anyhow::Result<[E; N]> {
        tensor_values::<E>(r, name)?.try_into().map_err(|_| anyhow::anyhow!("tensor {name:?} must have {N} values"))
    }
    fn schema(name: &str) -> Vec<FieldSchema> {
        vec![FieldSchema::tensor(name, E::DTYPE, 1)]
    }
}

/// A row-major 3x3 matrix held flat as nine values, stored `[3, 3]`.
pub struct Matrix3;
impl Codec<[f64; 9]> for Matrix3 {
    fn put(value: &[f64; 9], r: &mut Record, name: &str) {
        r.put(name, Tensor::f64(vec![3, 3], *value));
    }
    fn get(r: &Record, name: &str) -> anyhow::Result<[f64; 9]> {
        tensor_values::<f64>(r, name)?.try_into().map_err(|_| anyhow::anyhow!("tensor {name:?} must be 3x3"))
    }
    fn schema(name: &str) -> Vec<FieldSchema> {
        vec![FieldSchema::tensor(name, "F64", 2)]
    }
}

/// A variable-length vector `[n]` (per-point values, ids, joint values).
pub struct List;
impl<E: Elem> Codec<Vec<E>> for List {
    fn put(value: &Vec<E>, r: &mut Record, name: &str) {
        r.put(name, E::tensor(vec![value.len()], value.iter().copied()));
    }
    fn get(r: &Record, name: &str) -> anyhow::Result<Vec<E>> {
        tensor_values(r, name)
    }
    fn schema(name: &str) -> Vec<FieldSchema> {
        vec![FieldSchema::tensor(name, E::DTYPE, 1)]
    }
}

/// A per-point list `[n]` that is stored only when it says something: an empty list writes
/// nothing and a missing entry reads as empty (shards written before the field existed, or
/// with nothing to mark, read alike).
pub struct OptionalList;
impl<E: Elem> Codec<Vec<E>> for OptionalList {
    fn put(value: &Vec<E>, r: &mut Record, name: &str) {
        if !value.is_empty() {
            List::put(value, r, name);
        }
    }
    fn get(r: &Record, name: &str) -> anyhow::Result<Vec<E>> {
        if r.tensors.contains_key(name) {
            List::get(r, name)
        } else {
            Ok(Vec::new())
        }
    }
    fn schema(name: &str) -> Vec<FieldSchema> {
        vec![FieldSchema { optional: true, ..FieldSchema::tensor(name, E::DTYPE, 1) }]
    }
}

/// Rows of `N` values `[n, N]` (points, normals, forces, triangles).
pub struct Rows;
impl<E: Elem, const N: usize> Codec<Vec<[E; N]>> for Rows {
    fn put(value: &Vec<[E; N]>, r: &mut Record, name: &str) {
        r.put(name, E::tensor(vec![value.len(), N], value.iter().flatten().copied()));
    }
    fn get(r: &Record, name: &str) -> anyhow::Result<Vec<[E; N]>> {
        let flat = tensor_values::<E>(r, name)?;
        if flat.len() % N != 0 {
            bail!("tensor {name:?} has {} values, not rows of {N}", flat.len());
        }
        Ok(flat.chunks_exact(N).map(|c| std::array::from_fn(|i| c[i])).collect())
    }
    fn schema(name: &str) -> Vec<FieldSchema> {
        vec![FieldSchema::tensor(name, E::DTYPE, 2)]
    }
}

/// A group of fields that is written whole or not at all (an articulated object's joint).
/// The field's own name is not stored: the group's entries are.
pub struct Nested;
impl<T: Fields> Codec<Option<T>> for Nested {
    fn put(value: &Option<T>, r: &mut Record, _name: &str) {
        if let Some(v) = value {
            v.put_fields(r);
        }
    }
    fn get(r: &Record, _name: &str) -> anyhow::Result<Option<T>> {
        let present = r.meta.contains_key(T::FIRST) || r.tensors.contains_key(T::FIRST);
        present.then(|| T::get_fields(r)).transpose()
    }
    fn schema(_name: &str) -> Vec<FieldSchema> {
        T::fields_schema().into_iter().map(|f| FieldSchema { optional: true, ..f }).collect()
    }
}

/// Declares a record (or a group of fields) once: the struct, its encoding into a [`Record`],
/// its decoding, and the list of what it stores ([`Fields::fields_schema`]).
///
/// ```ignore
/// record! {
///     /// One push of one body.
///     pub struct PushRecord in "push_example" {
///         /// Which body.
///         body_id: String => Text,
///         points: Vec<[f32; 3]> => Rows,
///     }
///     derived { target_motion: Vec<[f32; 3]> => Rows = |r: &PushRecord| motion(r) }
/// }
/// ```
/// With `in "<kind>"` the record also writes its kind as the metadata key `kind`. Derived
/// entries are computed from the other fields when writing and not read back.
#[macro_export]
macro_rules! record {
    (
        $(#[$meta:meta])*
        pub struct $name:ident $(in $kind:literal)? {
            $( $(#[$fmeta:meta])* $field:ident : $ty:ty => $codec:ty ),* $(,)?
        }
        $( derived { $( $dfield:ident : $dty:ty => $dcodec:ty = $dfn:expr ),* $(,)? } )?
    ) => {
        $(#[$meta])*
        #[derive(Clone, Debug, Default, PartialEq)]
        pub struct $name {
            $( $(#[$fmeta])* pub $field: $ty, )*
        }

        impl $crate::fields::Fields for $name {
            const FIRST: &'static str = $crate::record!(@first $($kind)? ; $(stringify!($field)),*);
            fn put_fields(&self, r: &mut $crate::Record) {
                $( r.meta.insert("kind".into(), $kind.into()); )?
                $( <$codec as $crate::fields::Codec<$ty>>::put(&self.$field, r, stringify!($field)); )*
                $($( {
                    let value: $dty = ($dfn)(self);
                    <$dcodec as $crate::fields::Codec<$dty>>::put(&value, r, stringify!($dfield));
                } )*)?
            }
            fn get_fields(r: &$crate::Record) -> anyhow::Result<$name> {
                use anyhow::Context as _;
                Ok($name {
                    $( $field: <$codec as $crate::fields::Codec<$ty>>::get(r, stringify!($field))
                        .with_context(|| concat!(stringify!($name), ".", stringify!($field)))?, )*
                })
            }
            fn fields_schema() -> Vec<$crate::fields::FieldSchema> {
                let mut out = Vec::new();
                $( let _ = $kind; out.push($crate::fields::FieldSchema::meta("kind")); )?
                $( out.extend(<$codec as $crate::fields::Codec<$ty>>::schema(stringify!($field))); )*
                $($( out.extend(<$dcodec as $crate::fields::Codec<$dty>>::schema(stringify!($dfield))); )*)?
                out
            }
        }

        impl $name {
            /// The record as a safetensors payload's metadata and tensors.
            pub fn to_record(&self) -> $crate::Record {
                let mut r = $crate::Record::default();
                $crate::fields::Fields::put_fields(self, &mut r);
                r
            }
            /// Reads the record back; a missing or mistyped entry is an error naming it.
            pub fn from_record(r: &$crate::Record) -> anyhow::Result<$name> {
                $crate::fields::Fields::get_fields(r)
            }
        }
    };
    (@first $kind:literal ; $($f:expr),*) => { "kind" };
    (@first ; $first:expr $(, $f:expr)*) => { $first };
}
