//! The bytes a glTF file points to, read and checked by gridtrace itself before anything is
//! allocated from them: buffers (GLB chunk, data URI or file, bounded by the declared
//! `byteLength`, regular files only) and accessors (type, component type, offsets, strides and
//! sparse substitution against their views and buffers, as the glTF 2.0 spec states them).
//! The glTF crate's own readers assume valid input and panic on some invalid files; none of
//! them is called on data that has not passed these checks.

use std::io::Read;
use std::path::Path;

use base64::Engine;
use gltf::json::accessor::{ComponentType, Type};
use gltf::json::validation::Checked;
use gltf::json::Root;

/// An accessor without a `bufferView` is all zeros (plus sparse values); none may be larger
/// than this many elements, so a declared count cannot make the loader allocate unboundedly.
pub const MAX_VIEWLESS_ELEMENTS: u64 = 1 << 26;

/// Reads buffer `index` of `root`: the GLB binary chunk, a `data:` URI or a file beside the
/// scene (`base`). A file must be a regular file holding at least `byteLength` bytes; only
/// `byteLength` bytes are read. With `confine`, the file must lie inside `base`.
pub fn read_buffer(
    root: &Root,
    index: usize,
    base: &Path,
    confine: bool,
    glb_blob: &mut Option<Vec<u8>>,
) -> Result<Vec<u8>, String> {
    let buffer = &root.buffers[index];
    let declared = buffer.byte_length.0;
    let data = match buffer.uri.as_deref() {
        None => {
            if index != 0 {
                return Err("has no uri, and only buffer 0 may live in a GLB's binary chunk".into());
            }
            glb_blob.take().ok_or("has no uri and the file has no GLB binary chunk")?
        }
        Some(uri) if uri.starts_with("data:") => {
            let (_, payload) = uri.split_once(";base64,").ok_or("is a data URI without ;base64,")?;
            // Base64 makes 3 bytes of every 4 characters: refuse before decoding a huge one.
            let decoded_len = payload.len() as u64 / 4 * 3;
            if decoded_len > declared.saturating_add(3) {
                return Err(format!("holds a data URI of about {decoded_len} bytes but the glTF declares {declared}"));
            }
            base64::engine::general_purpose::STANDARD
                .decode(payload)
                .map_err(|e| format!("has a data URI that is not valid base64: {e}"))?
        }
        Some(uri) => {
            let path = relative_file(uri, base, confine)?;
            let meta = std::fs::metadata(&path).map_err(|e| format!("cannot read {}: {e}", path.display()))?;
            if meta.len() < declared {
                return Err(format!("{} holds {} bytes but the glTF declares {declared}", path.display(), meta.len()));
            }
            read_file(&path, declared)?
        }
    };
    if (data.len() as u64) < declared {
        return Err(format!("holds {} bytes but the glTF declares {declared}", data.len()));
    }
    Ok(data)
}

/// The file a relative URI names beside the scene (`base`): a regular file, inside `base` with
/// `confine`. Schemes other than `data:` (handled by the callers) are refused.
fn relative_file(uri: &str, base: &Path, confine: bool) -> Result<std::path::PathBuf, String> {
    // A scheme (`file:`, `http:`): only relative references and data URIs are read.
    if let Some((scheme, _)) = uri.split_once(':') {
        if !scheme.is_empty() && !scheme.contains('/') && scheme.len() > 1 {
            return Err(format!("has a {scheme}: uri; gridtrace reads relative paths and data: URIs"));
        }
    }
    let relative = percent_decode(uri)?;
    let path = base.join(&relative);
    if confine {
        let inside = match (std::fs::canonicalize(&path), std::fs::canonicalize(base)) {
            (Ok(p), Ok(b)) => p.starts_with(b),
            _ => !Path::new(&relative).is_absolute() && !relative.split(['/', '\\']).any(|c| c == ".."),
        };
        if !inside {
            return Err(format!("names {relative}, outside the scene's folder (reads are confined to it)"));
        }
    }
    if let Ok(meta) = std::fs::metadata(&path) {
        if !meta.is_file() {
            return Err(format!("names {}, which is not a regular file", path.display()));
        }
    }
    Ok(path)
}

/// At most `limit` bytes of the file at `path`.
fn read_file(path: &Path, limit: u64) -> Result<Vec<u8>, String> {
    let len = std::fs::metadata(path).map_err(|e| format!("cannot read {}: {e}", path.display()))?.len().min(limit);
    let mut data = Vec::new();
    data.try_reserve_exact(len as usize).map_err(|_| format!("cannot allocate {len} bytes"))?;
    std::fs::File::open(path)
        .and_then(|f| f.take(limit).read_to_end(&mut data))
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    Ok(data)
}

/// Most bytes of one encoded image file gridtrace reads.
pub const MAX_IMAGE_FILE_BYTES: u64 = 1 << 28;

/// The encoded bytes of image `index` of `root`: a buffer view, a `data:` URI or a file beside
/// the scene (checked as [`read_buffer`] checks buffer files). `Ok(None)`: the file does not
/// exist (a model whose images were left out; the caller warns and uses the factors).
pub fn read_image(
    root: &Root,
    buffers: &[Vec<u8>],
    index: usize,
    base: &Path,
    confine: bool,
) -> Result<Option<Vec<u8>>, String> {
    let image = &root.images[index];
    if let Some(view) = image.buffer_view {
        let e = elements(root, buffers, view.value(), 0, 1, 0, 1, true)?;
        return Ok(Some(e.bytes.to_vec()));
    }
    let uri = image.uri.as_deref().ok_or("has neither a uri nor a bufferView")?;
    if uri.starts_with("data:") {
        let (_, payload) = uri.split_once(";base64,").ok_or("is a data URI without ;base64,")?;
        let decoded = base64::engine::general_purpose::STANDARD
            .decode(payload)
            .map_err(|e| format!("has a data URI that is not valid base64: {e}"))?;
        return Ok(Some(decoded));
    }
    let path = relative_file(uri, base, confine)?;
    if !path.exists() {
        return Ok(None);
    }
    let data = read_file(&path, MAX_IMAGE_FILE_BYTES + 1)?;
    if data.len() as u64 > MAX_IMAGE_FILE_BYTES {
        return Err(format!("{} is larger than {MAX_IMAGE_FILE_BYTES} bytes", path.display()));
    }
    Ok(Some(data))
}

/// A URI reference's percent-escapes decoded (RFC 3986), as UTF-8.
fn percent_decode(uri: &str) -> Result<String, String> {
    let bytes = uri.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = bytes.get(i + 1..i + 3).and_then(|h| std::str::from_utf8(h).ok());
            let value = hex.and_then(|h| u8::from_str_radix(h, 16).ok());
            out.push(value.ok_or_else(|| format!("has a uri with a malformed percent-escape: {uri}"))?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).map_err(|_| format!("has a uri whose percent-escapes are not UTF-8: {uri}"))
}

/// What an accessor must hold to be read as some attribute.
#[derive(Clone, Copy, Debug)]
pub enum Expect {
    /// `VEC3` of `FLOAT`, not normalized (POSITION, NORMAL).
    Vec3Float,
    /// `SCALAR` of `UNSIGNED_BYTE`, `UNSIGNED_SHORT` or `UNSIGNED_INT` (indices).
    Indices,
    /// `VEC2` of `FLOAT`, or of normalized `UNSIGNED_BYTE` / `UNSIGNED_SHORT` (TEXCOORD_n).
    Vec2Texcoord,
    /// `SCALAR` of `FLOAT` (an animation sampler's key times).
    ScalarFloat,
    /// `VEC4` of `FLOAT`, or of normalized `BYTE`, `UNSIGNED_BYTE`, `SHORT` or `UNSIGNED_SHORT`
    /// (an animation's rotation quaternions).
    Vec4Rotation,
}

fn component_size(c: ComponentType) -> usize {
    match c {
        ComponentType::I8 | ComponentType::U8 => 1,
        ComponentType::I16 | ComponentType::U16 => 2,
        ComponentType::U32 | ComponentType::F32 => 4,
    }
}

fn component_name(c: ComponentType) -> &'static str {
    match c {
        ComponentType::I8 => "BYTE",
        ComponentType::U8 => "UNSIGNED_BYTE",
        ComponentType::I16 => "SHORT",
        ComponentType::U16 => "UNSIGNED_SHORT",
        ComponentType::U32 => "UNSIGNED_INT",
        ComponentType::F32 => "FLOAT",
    }
}

fn type_name(t: Type) -> &'static str {
    match t {
        Type::Scalar => "SCALAR",
        Type::Vec2 => "VEC2",
        Type::Vec3 => "VEC3",
        Type::Vec4 => "VEC4",
        Type::Mat2 => "MAT2",
        Type::Mat3 => "MAT3",
        Type::Mat4 => "MAT4",
    }
}

/// The bytes of `count` elements of `element` bytes each, `stride` apart, starting at
/// `offset` in buffer view `view`: checked against the view and its buffer.
struct Elements<'a> {
    bytes: &'a [u8],
    stride: usize,
}

impl Elements<'_> {
    fn get(&self, i: usize, at: usize, size: usize) -> &[u8] {
        &self.bytes[i * self.stride + at..][..size]
    }
}

#[allow(clippy::too_many_arguments)]
fn elements<'a>(
    root: &Root,
    buffers: &'a [Vec<u8>],
    view: usize,
    offset: u64,
    count: u64,
    element: usize,
    align: usize,
    strided: bool,
) -> Result<Elements<'a>, String> {
    let v = root.buffer_views.get(view).ok_or_else(|| format!("bufferView {view} does not exist"))?;
    let buffer = v.buffer.value();
    let data =
        buffers.get(buffer).ok_or_else(|| format!("bufferView {view} names buffer {buffer}, which does not exist"))?;
    let (view_offset, view_length) = (v.byte_offset.map_or(0, |o| o.0), v.byte_length.0);
    let view_end = view_offset.checked_add(view_length).ok_or("bufferView extent overflows")?;
    if view_end > data.len() as u64 {
        return Err(format!(
            "bufferView {view} spans bytes {view_offset}..{view_end} of buffer {buffer}, which holds {}",
            data.len()
        ));
    }
    let stride = match v.byte_stride {
        Some(_) if !strided => {
            return Err(format!("bufferView {view} has a byteStride, which index data must not have"))
        }
        Some(s) => s.0,
        None => element,
    };
    if stride < element {
        return Err(format!("bufferView {view} has byteStride {stride}, smaller than its {element}-byte element"));
    }
    if stride % align != 0 || offset % align as u64 != 0 || (view_offset + offset) % align as u64 != 0 {
        return Err(format!("accessor data at offset {offset} stride {stride} is not aligned to {align} bytes"));
    }
    let needed = (count.max(1) - 1)
        .checked_mul(stride as u64)
        .and_then(|n| n.checked_add(offset + element as u64))
        .ok_or("accessor extent overflows")?;
    if count > 0 && needed > view_length {
        return Err(format!("reads {needed} bytes of bufferView {view}, which holds {view_length}"));
    }
    let start = (view_offset + offset) as usize;
    Ok(Elements { bytes: &data[start..view_end as usize], stride })
}

/// Reads accessor `index` as `expect` says: one `[f32; 3]` or one `u32` (in `out_u32`) per
/// element. Errors name the problem in the accessor's own terms.
pub fn read_accessor(root: &Root, buffers: &[Vec<u8>], index: usize, expect: Expect) -> Result<Accessed, String> {
    let a = root.accessors.get(index).ok_or_else(|| format!("accessor {index} does not exist"))?;
    let (Checked::Valid(component), Checked::Valid(kind)) = (a.component_type, a.type_) else {
        return Err(format!("accessor {index} has an invalid type or componentType"));
    };
    let component = component.0;
    let describe = || format!("{} of {}", type_name(kind), component_name(component));
    let count = a.count.0;
    if count == 0 {
        return Err(format!("accessor {index} has count 0 (glTF requires at least 1)"));
    }
    match expect {
        Expect::Vec3Float if kind != Type::Vec3 || component != ComponentType::F32 || a.normalized => {
            return Err(format!("accessor {index} is {}, where gridtrace reads VEC3 of FLOAT", describe()));
        }
        Expect::Vec2Texcoord
            if kind != Type::Vec2
                || !matches!(
                    (component, a.normalized),
                    (ComponentType::F32, false) | (ComponentType::U8, true) | (ComponentType::U16, true)
                ) =>
        {
            return Err(format!(
                "accessor {index} is {}{}; glTF texture coordinates are VEC2 of FLOAT or of normalized \
                 UNSIGNED_BYTE or UNSIGNED_SHORT",
                describe(),
                if a.normalized { " (normalized)" } else { "" }
            ));
        }
        Expect::ScalarFloat if kind != Type::Scalar || component != ComponentType::F32 || a.normalized => {
            return Err(format!("accessor {index} is {}; glTF key times are SCALAR of FLOAT", describe()));
        }
        Expect::Vec4Rotation
            if kind != Type::Vec4
                || !matches!(
                    (component, a.normalized),
                    (ComponentType::F32, false)
                        | (ComponentType::I8 | ComponentType::U8 | ComponentType::I16 | ComponentType::U16, true)
                ) =>
        {
            return Err(format!(
                "accessor {index} is {}{}; glTF rotations are VEC4 of FLOAT or of normalized 8- or 16-bit integers",
                describe(),
                if a.normalized { " (normalized)" } else { "" }
            ));
        }
        Expect::Indices
            if kind != Type::Scalar
                || !matches!(component, ComponentType::U8 | ComponentType::U16 | ComponentType::U32)
                || a.normalized =>
        {
            return Err(format!(
                "index accessor {index} is {}; glTF indices are SCALAR of UNSIGNED_BYTE, UNSIGNED_SHORT or UNSIGNED_INT",
                describe()
            ));
        }
        _ => {}
    }
    let size = component_size(component);
    let element = match expect {
        Expect::Vec3Float => 12,
        Expect::Indices => size,
        Expect::Vec2Texcoord => 2 * size,
        Expect::ScalarFloat => 4,
        Expect::Vec4Rotation => 4 * size,
    };
    let read_u32 = |e: &Elements, i: usize| -> u32 {
        let b = e.get(i, 0, size);
        match size {
            1 => b[0] as u32,
            2 => u16::from_le_bytes([b[0], b[1]]) as u32,
            _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        }
    };
    let read_vec3 = |e: &Elements, i: usize| -> [f32; 3] {
        std::array::from_fn(|c| f32::from_le_bytes(e.get(i, 4 * c, 4).try_into().expect("4 bytes")))
    };
    let read_vec2 = |e: &Elements, i: usize| -> [f32; 2] {
        std::array::from_fn(|c| {
            let b = e.get(i, size * c, size);
            match size {
                1 => b[0] as f32 / 255.0,
                2 => u16::from_le_bytes([b[0], b[1]]) as f32 / 65535.0,
                _ => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            }
        })
    };
    // glTF's normalized integers: signed ones clamp at -1 (the most negative value is -1 too).
    let normalized = |b: &[u8]| -> f32 {
        match (component, size) {
            (ComponentType::I8, _) => (b[0] as i8 as f32 / 127.0).max(-1.0),
            (ComponentType::I16, _) => (i16::from_le_bytes([b[0], b[1]]) as f32 / 32767.0).max(-1.0),
            (_, 1) => b[0] as f32 / 255.0,
            (_, 2) => u16::from_le_bytes([b[0], b[1]]) as f32 / 65535.0,
            _ => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        }
    };
    let read_scalar =
        |e: &Elements, i: usize| -> f32 { f32::from_le_bytes(e.get(i, 0, 4).try_into().expect("4 bytes")) };
    let read_vec4 =
        |e: &Elements, i: usize| -> [f32; 4] { std::array::from_fn(|c| normalized(e.get(i, size * c, size))) };
    let mut out = match a.buffer_view {
        Some(view) => {
            let strided = !matches!(expect, Expect::Indices);
            let e =
                elements(root, buffers, view.value(), a.byte_offset.map_or(0, |o| o.0), count, element, size, strided)
                    .map_err(|m| format!("accessor {index}: {m}"))?;
            match expect {
                Expect::Vec3Float => Accessed::Vec3((0..count as usize).map(|i| read_vec3(&e, i)).collect()),
                Expect::Indices => Accessed::U32((0..count as usize).map(|i| read_u32(&e, i)).collect()),
                Expect::Vec2Texcoord => Accessed::Vec2((0..count as usize).map(|i| read_vec2(&e, i)).collect()),
                Expect::ScalarFloat => Accessed::Scalar((0..count as usize).map(|i| read_scalar(&e, i)).collect()),
                Expect::Vec4Rotation => Accessed::Vec4((0..count as usize).map(|i| read_vec4(&e, i)).collect()),
            }
        }
        None if a.sparse.is_none() => {
            return Err(format!("accessor {index} has neither a bufferView nor sparse values"));
        }
        None => {
            if count > MAX_VIEWLESS_ELEMENTS {
                return Err(format!(
                    "accessor {index} without a bufferView declares {count} elements, more than the {MAX_VIEWLESS_ELEMENTS} gridtrace allocates for one"
                ));
            }
            match expect {
                Expect::Vec3Float => Accessed::Vec3(vec![[0.0; 3]; count as usize]),
                Expect::Indices => Accessed::U32(vec![0; count as usize]),
                Expect::Vec2Texcoord => Accessed::Vec2(vec![[0.0; 2]; count as usize]),
                Expect::ScalarFloat => Accessed::Scalar(vec![0.0; count as usize]),
                Expect::Vec4Rotation => Accessed::Vec4(vec![[0.0; 4]; count as usize]),
            }
        }
    };
    if let Some(sparse) = &a.sparse {
        let n = sparse.count.0;
        if n == 0 || n > count {
            return Err(format!(
                "accessor {index}: sparse count {n} must be between 1 and the accessor's count {count}"
            ));
        }
        let Checked::Valid(index_type) = sparse.indices.component_type else {
            return Err(format!("accessor {index}: sparse indices have an invalid componentType"));
        };
        let index_size = component_size(index_type.0);
        if !matches!(index_type.0, ComponentType::U8 | ComponentType::U16 | ComponentType::U32) {
            return Err(format!("accessor {index}: sparse indices must be unsigned"));
        }
        let ie = elements(
            root,
            buffers,
            sparse.indices.buffer_view.value(),
            sparse.indices.byte_offset.0,
            n,
            index_size,
            index_size,
            false,
        )
        .map_err(|m| format!("accessor {index}: sparse indices: {m}"))?;
        let ve = elements(
            root,
            buffers,
            sparse.values.buffer_view.value(),
            sparse.values.byte_offset.0,
            n,
            element,
            size,
            false,
        )
        .map_err(|m| format!("accessor {index}: sparse values: {m}"))?;
        let mut previous: Option<u32> = None;
        for k in 0..n as usize {
            let b = ie.get(k, 0, index_size);
            let target = match index_size {
                1 => b[0] as u32,
                2 => u16::from_le_bytes([b[0], b[1]]) as u32,
                _ => u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            };
            if target as u64 >= count {
                return Err(format!("accessor {index}: sparse index {target} is past its count {count}"));
            }
            if previous.is_some_and(|p| target <= p) {
                return Err(format!(
                    "accessor {index}: sparse indices are not strictly increasing ({target} after {previous:?})",
                    previous = previous.unwrap_or(0)
                ));
            }
            previous = Some(target);
            match &mut out {
                Accessed::Vec3(v) => v[target as usize] = read_vec3(&ve, k),
                Accessed::U32(v) => v[target as usize] = read_u32(&ve, k),
                Accessed::Vec2(v) => v[target as usize] = read_vec2(&ve, k),
                Accessed::Scalar(v) => v[target as usize] = read_scalar(&ve, k),
                Accessed::Vec4(v) => v[target as usize] = read_vec4(&ve, k),
            }
        }
    }
    if let (Expect::Indices, Accessed::U32(v)) = (expect, &out) {
        let restart = match size {
            1 => u8::MAX as u32,
            2 => u16::MAX as u32,
            _ => u32::MAX,
        };
        if let Some(i) = v.iter().position(|&x| x == restart) {
            return Err(format!(
                "index accessor {index} holds {restart} at element {i}: the primitive-restart value, which glTF disallows"
            ));
        }
    }
    Ok(out)
}

/// What [`read_accessor`] read.
#[derive(Clone, Debug, PartialEq)]
pub enum Accessed {
    /// Three floats per element.
    Vec3(Vec<[f32; 3]>),
    /// One unsigned integer per element.
    U32(Vec<u32>),
    /// Two floats per element (normalized integers already divided out).
    Vec2(Vec<[f32; 2]>),
    /// One float per element.
    Scalar(Vec<f32>),
    /// Four floats per element (normalized integers already divided out).
    Vec4(Vec<[f32; 4]>),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percent_escapes_decode_and_bad_ones_are_refused() {
        assert_eq!(percent_decode("a%20b.bin").unwrap(), "a b.bin");
        assert_eq!(percent_decode("plain.bin").unwrap(), "plain.bin");
        assert!(percent_decode("%FF%FE.bin").unwrap_err().contains("not UTF-8"));
        assert!(percent_decode("%G1.bin").unwrap_err().contains("malformed"));
        assert!(percent_decode("a%2").unwrap_err().contains("malformed"));
    }
}
