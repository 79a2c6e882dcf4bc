//! Bulk numeric arrays that travel as base64 of little-endian bytes (bit-exact, cheap to encode).
//!
//! `F64Array`, `U32Array`, `U64Array` and `Bytes` wrap a `Vec` and serialise as one base64 string (standard
//! alphabet, with padding) of the values' little-endian bytes. Their JSON Schema is
//! `{"type": "string", "contentEncoding": "base64", "x-element-type": "f64", "description":
//! "… little-endian f64 …"}`, which every MCAP tool and Foxglove understands. Encoding goes through a per-thread scratch buffer,
//! so serialising a message allocates nothing once the buffers have grown.

use std::borrow::Cow;
use std::cell::{Cell, RefCell};
use std::fmt;
use std::io::Write as _;

use base64_simd::STANDARD;
use schemars::{JsonSchema, Schema, SchemaGenerator, json_schema};
use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

thread_local! {
    /// Raw little-endian bytes of the array being encoded or decoded.
    static BYTES: RefCell<Vec<u8>> = const { RefCell::new(Vec::new()) };
    /// The base64 text of the array being encoded.
    static TEXT: RefCell<String> = const { RefCell::new(String::new()) };
    /// The blob of a binary process frame, while one is encoded or decoded on this thread
    /// ([`with_blob_sink`], [`with_blob_source`]).
    static BLOB: RefCell<Blob> = const { RefCell::new(Blob::Off) };
    /// Bytes written so far by the JSON writer of a spliced encoding ([`encode_json_spliced`]).
    static JSON_POS: Cell<usize> = const { Cell::new(0) };
    /// The skeleton and the mark list of a spliced encoding, kept between calls.
    static SPLICE: RefCell<SpliceScratch> = const { RefCell::new(SpliceScratch::new()) };
}

/// Where a bulk array goes in a spliced encoding: its placeholder `""` at byte `at` of the
/// skeleton, its little-endian bytes at `offset..offset + len` of the blob.
#[derive(Debug, Clone, Copy)]
struct Mark {
    at: usize,
    offset: usize,
    len: usize,
}

/// Buffers of a spliced encoding, reused so that encoding allocates nothing once they have grown.
struct SpliceScratch {
    skeleton: Vec<u8>,
    blob: Vec<u8>,
    marks: Vec<Mark>,
}

impl SpliceScratch {
    const fn new() -> Self {
        Self { skeleton: Vec::new(), blob: Vec::new(), marks: Vec::new() }
    }
}

/// What the bulk arrays serialised on this thread do with their bytes.
enum Blob {
    /// base64 strings (the log, and the process wire by default).
    Off,
    /// Serialising a binary frame: arrays append their bytes here and serialise a reference.
    Sink(Vec<u8>),
    /// Deserialising a binary frame: references are read from here.
    Source(Vec<u8>),
    /// A spliced JSON encoding: arrays append their bytes to the blob, note where their
    /// placeholder goes, and serialise `""`.
    Splice(Vec<u8>, Vec<Mark>),
}

/// The prefix of a bulk array stored in a frame's blob: `"bin:OFFSET:LEN"` (byte offset and
/// byte length in the blob). base64 never holds a `:`, so the two forms cannot be confused.
pub const BLOB_REF_PREFIX: &str = "bin:";

/// Restores the thread's blob mode when a serialisation ends, also by unwinding.
struct BlobGuard<'a>(&'a mut Vec<u8>);

impl Drop for BlobGuard<'_> {
    fn drop(&mut self) {
        BLOB.with(|b| {
            if let Blob::Sink(v) | Blob::Source(v) =
                std::mem::replace(&mut *b.borrow_mut(), Blob::Off)
            {
                *self.0 = v;
            }
        });
    }
}

/// Runs `f` (a serialisation) with the bulk arrays writing their little-endian bytes to the
/// end of `sink` and serialising `"bin:OFFSET:LEN"` references instead of base64. `sink`'s
/// buffer is moved in and back, so nothing is allocated once it has grown.
pub fn with_blob_sink<R>(sink: &mut Vec<u8>, f: impl FnOnce() -> R) -> R {
    BLOB.with(|b| *b.borrow_mut() = Blob::Sink(std::mem::take(sink)));
    let _guard = BlobGuard(sink);
    f()
}

/// Runs `f` (a deserialisation) with `"bin:OFFSET:LEN"` references read from `source`
/// (base64 strings are still accepted).
pub fn with_blob_source<R>(source: &mut Vec<u8>, f: impl FnOnce() -> R) -> R {
    BLOB.with(|b| *b.borrow_mut() = Blob::Source(std::mem::take(source)));
    let _guard = BlobGuard(source);
    f()
}

/// Appends `values` to the blob sink and serialises the `"bin:OFFSET:LEN"` reference to them
/// (formatted on the stack); `Err(serializer)` back when no sink is active.
fn serialize_into_blob<T: LeElement, S: Serializer>(
    values: &[T],
    serializer: S,
) -> Result<Result<S::Ok, S::Error>, S> {
    let at = BLOB.with(|b| match &mut *b.borrow_mut() {
        Blob::Sink(sink) => {
            let offset = sink.len();
            put_all_le(values, sink);
            Some(offset)
        }
        _ => None,
    });
    let Some(offset) = at else {
        return match splice_mark(values) {
            true => Ok(serializer.serialize_str("")),
            false => Err(serializer),
        };
    };
    // "bin:" + two u64 in decimal (at most 20 digits each) + ":" fits in 48 bytes.
    let mut buf = [0u8; 48];
    let mut w = &mut buf[..];
    let _ = write!(w, "{BLOB_REF_PREFIX}{offset}:{}", values.len() * T::SIZE);
    let n = 48 - w.len();
    Ok(serializer.serialize_str(std::str::from_utf8(&buf[..n]).unwrap_or_default()))
}

/// In a spliced encoding, appends `values` to the blob and marks the placeholder about to be
/// written at the JSON writer's position; false when no spliced encoding is running.
fn splice_mark<T: LeElement>(values: &[T]) -> bool {
    BLOB.with(|b| match &mut *b.borrow_mut() {
        Blob::Splice(blob, marks) => {
            let offset = blob.len();
            put_all_le(values, blob);
            marks.push(Mark { at: JSON_POS.get(), offset, len: blob.len() - offset });
            true
        }
        _ => false,
    })
}

/// A `Write` into a `Vec` that publishes its length in [`JSON_POS`] after every write.
struct PosWriter<'a>(&'a mut Vec<u8>);

impl std::io::Write for PosWriter<'_> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.write_all(buf)?;
        Ok(buf.len())
    }
    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.0.extend_from_slice(buf);
        JSON_POS.set(self.0.len());
        Ok(())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Appends the JSON of `value` to `out`, byte for byte what `serde_json::to_writer` writes,
/// with the bulk arrays' base64 written straight into `out`.
///
/// serde_json would scan every base64 string for characters to escape and copy it twice; here
/// the value is serialised with each bulk array as a placeholder `""` (its bytes go to a blob,
/// its position to a mark), and the output is assembled from the skeleton with the base64 of
/// each array encoded into place. No allocation once the per-thread buffers have grown.
pub fn encode_json_spliced<T: Serialize + ?Sized>(
    value: &T,
    out: &mut Vec<u8>,
) -> Result<(), serde_json::Error> {
    let (mut skeleton, blob, marks) = SPLICE.with(|s| {
        let mut s = s.borrow_mut();
        (std::mem::take(&mut s.skeleton), std::mem::take(&mut s.blob), std::mem::take(&mut s.marks))
    });
    skeleton.clear();
    JSON_POS.set(0);
    let previous =
        BLOB.with(|b| std::mem::replace(&mut *b.borrow_mut(), Blob::Splice(blob, marks)));
    let r = serde_json::to_writer(PosWriter(&mut skeleton), value);
    let state = BLOB.with(|b| std::mem::replace(&mut *b.borrow_mut(), previous));
    let Blob::Splice(mut blob, mut marks) = state else {
        unreachable!("only this function sets the splice mode, and it restores it")
    };
    let r = r.and_then(|()| assemble(&skeleton, &blob, &marks, out));
    blob.clear();
    marks.clear();
    SPLICE.with(|s| {
        let mut s = s.borrow_mut();
        s.skeleton = skeleton;
        s.blob = blob;
        s.marks = marks;
    });
    r
}

/// Writes `skeleton` to `out` with the base64 of each marked blob range in its placeholder.
fn assemble(
    skeleton: &[u8],
    blob: &[u8],
    marks: &[Mark],
    out: &mut Vec<u8>,
) -> Result<(), serde_json::Error> {
    let text: usize = marks.iter().map(|m| m.len.div_ceil(3) * 4).sum();
    out.reserve(skeleton.len() + text);
    let mut from = 0;
    for m in marks {
        if skeleton.get(m.at..m.at + 2) != Some(b"\"\"") || m.at < from {
            return Err(serde::ser::Error::custom(format!(
                "internal: no array placeholder at byte {} of the JSON (a serializer that \
                 buffers its output cannot splice)",
                m.at
            )));
        }
        out.extend_from_slice(&skeleton[from..=m.at]);
        STANDARD.encode_append(&blob[m.offset..m.offset + m.len], out);
        from = m.at + 1;
    }
    out.extend_from_slice(&skeleton[from..]);
    Ok(())
}

/// Reads the values a `"bin:OFFSET:LEN"` reference (`reference` is the text after the prefix)
/// points to in the blob source into `out` (cleared first).
fn blob_read<T: LeElement>(reference: &str, out: &mut Vec<T>) -> Result<(), String> {
    let bad = || format!("'{BLOB_REF_PREFIX}{reference}' is not a blob reference OFFSET:LEN");
    let (o, l) = reference.split_once(':').ok_or_else(bad)?;
    let (offset, len): (usize, usize) =
        (o.parse().map_err(|_| bad())?, l.parse().map_err(|_| bad())?);
    BLOB.with(|b| {
        let b = b.borrow();
        let Blob::Source(blob) = &*b else {
            return Err(format!(
                "a blob reference '{BLOB_REF_PREFIX}{reference}' outside a binary frame (no \
                 `blob` frame came before this one)"
            ));
        };
        let end = offset.checked_add(len).filter(|&e| e <= blob.len()).ok_or_else(|| {
            format!(
                "the blob reference '{BLOB_REF_PREFIX}{reference}' runs past the end of the \
                 {}-byte blob",
                blob.len()
            )
        })?;
        if len % T::SIZE != 0 {
            return Err(format!(
                "{len} bytes is not a whole number of {} values ({} bytes each)",
                T::NAME,
                T::SIZE
            ));
        }
        get_all_le(&blob[offset..end], out);
        Ok(())
    })
}

/// Appends the little-endian bytes of `values` to `out` (one copy on little-endian machines).
fn put_all_le<T: LeElement>(values: &[T], out: &mut Vec<u8>) {
    #[cfg(target_endian = "little")]
    out.extend_from_slice(bytemuck::cast_slice(values));
    #[cfg(not(target_endian = "little"))]
    {
        out.reserve(values.len() * T::SIZE);
        for &v in values {
            v.put_le(out);
        }
    }
}

/// Replaces `out` with the values of the little-endian `bytes` (a whole number of values).
fn get_all_le<T: LeElement>(bytes: &[u8], out: &mut Vec<T>) {
    let n = bytes.len() / T::SIZE;
    if out.capacity() < n {
        // A buffer the last step's messages gave back, instead of fresh pages.
        super::pool::give(std::mem::replace(out, super::pool::take(n)));
    }
    out.clear();
    // One copy, no zero fill: straight from the bytes when they happen to be aligned for T.
    #[cfg(target_endian = "little")]
    if let Ok(values) = bytemuck::try_cast_slice::<u8, T>(&bytes[..n * T::SIZE]) {
        out.extend_from_slice(values);
        return;
    }
    out.extend(bytes.chunks_exact(T::SIZE).map(T::get_le));
}

/// Element types that can travel in a base64 array.
pub trait LeElement: bytemuck::Pod + super::pool::PoolElement {
    /// Size of one element in bytes.
    const SIZE: usize;
    /// Name used in schema descriptions and errors ("f64", "u32", "u64").
    const NAME: &'static str;
    /// Appends the little-endian bytes of `self` to `out`.
    fn put_le(self, out: &mut Vec<u8>);
    /// Reads one element from exactly `SIZE` little-endian bytes.
    fn get_le(bytes: &[u8]) -> Self;
}

macro_rules! le_element {
    ($t:ty, $n:expr, $name:expr) => {
        impl LeElement for $t {
            const SIZE: usize = $n;
            const NAME: &'static str = $name;
            #[inline]
            fn put_le(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
            #[inline]
            fn get_le(bytes: &[u8]) -> Self {
                let mut b = [0u8; $n];
                b.copy_from_slice(bytes);
                <$t>::from_le_bytes(b)
            }
        }
    };
}
le_element!(f64, 8, "f64");
le_element!(u8, 1, "u8");
le_element!(u32, 4, "u32");
le_element!(u64, 8, "u64");

/// Encodes `values` as base64 of their little-endian bytes and hands the text to `f`.
fn with_base64<T: LeElement, R>(values: &[T], f: impl FnOnce(&str) -> R) -> R {
    BYTES.with(|bytes| {
        TEXT.with(|text| {
            let mut bytes = bytes.borrow_mut();
            let mut text = text.borrow_mut();
            bytes.clear();
            put_all_le(values, &mut bytes);
            text.clear();
            STANDARD.encode_append(&*bytes, &mut *text);
            f(&text)
        })
    })
}

/// Decodes base64 text of little-endian `T` values into `out` (cleared first).
pub fn decode_base64_into<T: LeElement>(text: &str, out: &mut Vec<T>) -> Result<(), String> {
    BYTES.with(|bytes| {
        let mut bytes = bytes.borrow_mut();
        bytes.clear();
        STANDARD
            .decode_append(text.as_bytes(), &mut *bytes)
            .map_err(|e| format!("invalid base64 for a {} array: {e}", T::NAME))?;
        if bytes.len() % T::SIZE != 0 {
            return Err(format!(
                "{} bytes is not a whole number of {} values ({} bytes each)",
                bytes.len(),
                T::NAME,
                T::SIZE
            ));
        }
        get_all_le(&bytes, out);
        Ok(())
    })
}

/// Encodes `values` as a new base64 string (little-endian bytes).
pub fn encode_base64<T: LeElement>(values: &[T]) -> String {
    with_base64(values, str::to_owned)
}

/// A borrowed bulk array: serialises exactly like the owned array of its element type (base64,
/// or a blob reference inside a binary frame), for values a serialiser builds in scratch.
#[derive(Debug, Clone, Copy)]
pub struct LeSlice<'a, T>(pub &'a [T]);

impl<T: LeElement> Serialize for LeSlice<'_, T> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        match serialize_into_blob(self.0, serializer) {
            Ok(done) => done,
            Err(serializer) => with_base64(self.0, |text| serializer.serialize_str(text)),
        }
    }
}

macro_rules! le_array {
    ($name:ident, $t:ty, $doc:expr) => {
        #[doc = $doc]
        #[derive(Debug, Clone, Default, PartialEq)]
        pub struct $name(pub Vec<$t>);

        impl $name {
            /// Number of elements.
            pub fn len(&self) -> usize {
                self.0.len()
            }
            /// Whether the array has no elements.
            pub fn is_empty(&self) -> bool {
                self.0.is_empty()
            }
            /// The elements as a slice.
            pub fn as_slice(&self) -> &[$t] {
                &self.0
            }
        }

        impl From<Vec<$t>> for $name {
            fn from(v: Vec<$t>) -> Self {
                Self(v)
            }
        }

        impl std::ops::Deref for $name {
            type Target = [$t];
            fn deref(&self) -> &[$t] {
                &self.0
            }
        }

        impl Serialize for $name {
            fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
                LeSlice(&self.0).serialize(serializer)
            }
        }

        impl<'de> Deserialize<'de> for $name {
            fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
                struct V;
                impl<'de> Visitor<'de> for V {
                    type Value = $name;
                    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                        write!(f, "a base64 string of little-endian {} values", <$t>::NAME)
                    }
                    fn visit_str<E: de::Error>(self, text: &str) -> Result<$name, E> {
                        let mut out = Vec::new();
                        match text.strip_prefix(BLOB_REF_PREFIX) {
                            Some(reference) => blob_read::<$t>(reference, &mut out),
                            None => decode_base64_into::<$t>(text, &mut out),
                        }
                        .map_err(E::custom)?;
                        Ok($name(out))
                    }
                }
                deserializer.deserialize_str(V)
            }
        }

        impl JsonSchema for $name {
            fn inline_schema() -> bool {
                true
            }
            fn schema_name() -> Cow<'static, str> {
                Cow::Borrowed(stringify!($name))
            }
            fn json_schema(_generator: &mut SchemaGenerator) -> Schema {
                json_schema!({
                    "type": "string",
                    "contentEncoding": "base64",
                    "x-element-type": <$t>::NAME,
                    "description": concat!(
                        "base64 (standard alphabet, padded) of the little-endian bytes of ",
                        $doc
                    ),
                })
            }
        }
    };
}

le_array!(F64Array, f64, "an array of IEEE-754 binary64 (f64) values, 8 bytes each.");
le_array!(U32Array, u32, "an array of unsigned 32-bit integers (u32), 4 bytes each.");
le_array!(U64Array, u64, "an array of unsigned 64-bit integers (u64), 8 bytes each.");
le_array!(Bytes, u8, "a plain byte buffer (u8), 1 byte each.");
