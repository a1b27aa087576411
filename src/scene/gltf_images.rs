//! glTF textures into [`Texture`]s: the images materials use (base color, emissive,
//! metallic-roughness; normal and occlusion maps are not read) decoded once each through the
//! `image` crate (PNG, JPEG), from files beside the scene, `data:` URIs or buffer views. A
//! missing image file is not an error (shared models often come without their images): the
//! textures using it are left out with a warning. A corrupt one is an error.

use std::path::{Path, PathBuf};

use super::gltf_data;
use super::texture::{Image, Texture, UvTransform, Wrap, MAX_IMAGE_SIDE, MAX_TEXELS};
use crate::error::{Error, Result};

/// Largest allocation one decode may make (a 16384^2 RGBA16 image is 2 GiB: refused).
const MAX_DECODE_BYTES: u64 = 1 << 30;

/// What became of one glTF image.
#[derive(Clone, Copy, PartialEq)]
enum Loaded {
    /// Not needed yet.
    Untried,
    /// Its file does not exist.
    Missing,
    /// Decoded into `Scene::images[i]`.
    Image(u32),
}

/// Decodes the images textures ask for, each once, and makes their [`Texture`]s.
pub(super) struct TextureLoader<'a> {
    path: PathBuf,
    document: &'a gltf::Document,
    buffers: &'a [Vec<u8>],
    base: &'a Path,
    confine: bool,
    images: Vec<Loaded>,
    /// glTF texture index -> our texture index (or None: its image is missing).
    textures: Vec<Option<Option<u32>>>,
    /// Decoded images and textures so far.
    pub decoded: Vec<Image>,
    pub made: Vec<Texture>,
    /// Textures left out because their image file is missing.
    pub missing: usize,
    /// Texture references with `texCoord` other than 0, left out.
    pub other_texcoord: usize,
}

impl<'a> TextureLoader<'a> {
    pub fn new(
        path: &Path,
        document: &'a gltf::Document,
        buffers: &'a [Vec<u8>],
        base: &'a Path,
        confine: bool,
    ) -> Self {
        TextureLoader {
            path: path.to_owned(),
            document,
            buffers,
            base,
            confine,
            images: vec![Loaded::Untried; document.images().len()],
            textures: vec![None; document.textures().len()],
            decoded: Vec::new(),
            made: Vec::new(),
            missing: 0,
            other_texcoord: 0,
        }
    }

    /// Our texture for a material's texture slot, with the slot's `KHR_texture_transform`
    /// (whose `texCoord`, where given, overrides the slot's): a texture of its own where the
    /// transform is not the identity, shared by slots with the same one. None where it cannot
    /// be used, as [`texture`](Self::texture) says; an error for a transform that is not finite.
    pub fn slot(&mut self, info: &gltf::texture::Info) -> Result<Option<u32>> {
        let transform = info.texture_transform();
        let tex_coord = transform.as_ref().and_then(|t| t.tex_coord()).unwrap_or(info.tex_coord());
        let Some(base) = self.texture(info.texture(), tex_coord)? else { return Ok(None) };
        let Some(t) = transform else { return Ok(Some(base)) };
        let (offset, rotation, scale) = (t.offset(), t.rotation(), t.scale());
        if !offset.iter().chain(&scale).chain([&rotation]).all(|x| x.is_finite()) {
            return Err(Error::GltfInvalid {
                path: self.path.clone(),
                message: format!(
                    "texture {}: KHR_texture_transform offset {offset:?}, rotation {rotation}, scale {scale:?} must be finite",
                    info.texture().index()
                ),
            });
        }
        let Some(uv) = UvTransform::new(offset, rotation, scale) else { return Ok(Some(base)) };
        let made = Texture { transform: Some(uv), ..self.made[base as usize] };
        if let Some(same) = self.made.iter().position(|m| *m == made) {
            return Ok(Some(same as u32));
        }
        self.made.push(made);
        Ok(Some(self.made.len() as u32 - 1))
    }

    /// Our texture for a material's texture reference, or None where it cannot be used (its
    /// image missing, or it reads a texture coordinate set other than `TEXCOORD_0`).
    pub fn texture(&mut self, texture: gltf::Texture, tex_coord: u32) -> Result<Option<u32>> {
        if tex_coord != 0 {
            self.other_texcoord += 1;
            return Ok(None);
        }
        let index = texture.index();
        if let Some(done) = self.textures[index] {
            self.missing += done.is_none() as usize;
            return Ok(done);
        }
        // With the `allow_empty_texture` feature a texture may have no source: nothing to read.
        let Some(image) = texture.source().map(|i| i.index()) else {
            self.textures[index] = Some(None);
            self.missing += 1;
            return Ok(None);
        };
        if self.images[image] == Loaded::Untried {
            self.images[image] = self.decode(image)?;
        }
        let made = match self.images[image] {
            Loaded::Image(i) => {
                let sampler = texture.sampler();
                let wrap = |w: gltf::texture::WrappingMode| match w {
                    gltf::texture::WrappingMode::Repeat => Wrap::Repeat,
                    gltf::texture::WrappingMode::ClampToEdge => Wrap::ClampToEdge,
                    gltf::texture::WrappingMode::MirroredRepeat => Wrap::MirroredRepeat,
                };
                let (wrap_s, wrap_t) = (wrap(sampler.wrap_s()), wrap(sampler.wrap_t()));
                self.made.push(Texture { image: i, wrap_s, wrap_t, transform: None });
                Some(self.made.len() as u32 - 1)
            }
            _ => {
                self.missing += 1;
                None
            }
        };
        self.textures[index] = Some(made);
        Ok(made)
    }

    fn decode(&mut self, index: usize) -> Result<Loaded> {
        let json = &self.document.as_json().images[index];
        let name = json.uri.as_deref().filter(|u| !u.starts_with("data:")).or(json.name.as_deref());
        let fail = |message: String| Error::GltfImage {
            path: self.path.clone(),
            index,
            name: name.map_or(String::new(), |n| format!(" ({n})")),
            message,
        };
        let Some(bytes) = gltf_data::read_image(self.document.as_json(), self.buffers, index, self.base, self.confine)
            .map_err(fail)?
        else {
            return Ok(Loaded::Missing);
        };
        let mut reader = image::ImageReader::new(std::io::Cursor::new(&bytes[..]))
            .with_guessed_format()
            .map_err(|e| fail(format!("cannot read it: {e}")))?;
        if reader.format().is_none() {
            return Err(fail("is neither a PNG nor a JPEG image".into()));
        }
        let mut limits = image::Limits::default();
        limits.max_image_width = Some(1 << 16);
        limits.max_image_height = Some(1 << 16);
        limits.max_alloc = Some(MAX_DECODE_BYTES);
        reader.limits(limits);
        let decoded = reader.decode().map_err(|e| fail(format!("cannot decode it: {}", one_line(&e.to_string()))))?;
        let rgba = decoded.to_rgba8();
        let mut image = Image::from_rgba8(rgba.width(), rgba.height(), rgba.as_raw());
        while image.width.max(image.height) > MAX_IMAGE_SIDE {
            image = image.halved();
        }
        self.decoded.push(image);
        Ok(Loaded::Image(self.decoded.len() as u32 - 1))
    }

    /// Halves the largest image until all fit [`MAX_TEXELS`]; returns how many halvings it took.
    pub fn fit_budget(&mut self) -> usize {
        let mut halvings = 0;
        while self.decoded.iter().map(|i| i.texels.len() as u64).sum::<u64>() > MAX_TEXELS {
            let Some(largest) = (0..self.decoded.len()).max_by_key(|&i| self.decoded[i].texels.len()) else { break };
            self.decoded[largest] = self.decoded[largest].halved();
            halvings += 1;
        }
        halvings
    }
}

fn one_line(text: &str) -> String {
    text.lines().map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join(" ")
}
