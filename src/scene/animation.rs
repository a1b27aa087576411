//! glTF node animations evaluated at one instant (`--time`): each channel's sampler read and
//! checked, then its translation, rotation or scale interpolated at the time as glTF 2.0 says
//! (LINEAR: lerp, rotations by slerp along the shorter arc; STEP: the previous key; CUBICSPLINE:
//! the Hermite spline of the keys' values and tangents, rotations normalised), in f64. Before
//! the first key a channel holds its first value, after the last its last. Morph-target weights
//! are not modelled (the loader says so).

use std::collections::BTreeMap;

use glam::{DQuat, DVec3};
use gltf::animation::{Interpolation, Property};

use super::gltf_data::{read_accessor, Accessed, Expect};

/// A node's animated components at the instant; `None` keeps the node's own.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NodePose {
    /// Translation.
    pub translation: Option<DVec3>,
    /// Rotation (unit quaternion).
    pub rotation: Option<DQuat>,
    /// Scale.
    pub scale: Option<DVec3>,
}

/// What evaluating a file's animations found.
#[derive(Debug, Default)]
pub struct Posed {
    /// Per animated node index, its pose.
    pub nodes: BTreeMap<usize, NodePose>,
    /// Channels animating morph-target weights (not modelled).
    pub weight_channels: usize,
    /// The latest key time of any channel (the animations' length), 0 without channels.
    pub end: f64,
}

/// One sampler's keys: times, and per key one value (LINEAR, STEP) or three (CUBICSPLINE: in
/// tangent, value, out tangent), `N` components each.
struct Keys<const N: usize> {
    times: Vec<f64>,
    values: Vec<[f64; N]>,
    interpolation: Interpolation,
}

impl<const N: usize> Keys<N> {
    /// The value at `t` (glTF's interpolation of the keys).
    fn at(&self, t: f64) -> [f64; N] {
        let cubic = self.interpolation == Interpolation::CubicSpline;
        let value = |k: usize| if cubic { self.values[3 * k + 1] } else { self.values[k] };
        let last = self.times.len() - 1;
        if t <= self.times[0] {
            return value(0);
        }
        if t >= self.times[last] {
            return value(last);
        }
        // The key interval [k, k + 1] holding t (times strictly increase).
        let k = self.times.partition_point(|&key| key <= t) - 1;
        let (t0, t1) = (self.times[k], self.times[k + 1]);
        let dt = t1 - t0;
        let s = (t - t0) / dt;
        match self.interpolation {
            Interpolation::Step => value(k),
            Interpolation::Linear => {
                let (a, b) = (value(k), value(k + 1));
                std::array::from_fn(|c| a[c] + (b[c] - a[c]) * s)
            }
            Interpolation::CubicSpline => {
                let (p0, m0) = (self.values[3 * k + 1], self.values[3 * k + 2]);
                let (p1, m1) = (self.values[3 * (k + 1) + 1], self.values[3 * (k + 1)]);
                let (s2, s3) = (s * s, s * s * s);
                let (h00, h10, h01, h11) =
                    (2.0 * s3 - 3.0 * s2 + 1.0, s3 - 2.0 * s2 + s, -2.0 * s3 + 3.0 * s2, s3 - s2);
                std::array::from_fn(|c| h00 * p0[c] + h10 * dt * m0[c] + h01 * p1[c] + h11 * dt * m1[c])
            }
        }
    }
}

/// Every node animation of `root` at time `t` (seconds on the animations' timeline).
pub fn pose_at(document: &gltf::Document, buffers: &[Vec<u8>], t: f64) -> Result<Posed, String> {
    let root = document.as_json();
    let mut posed = Posed::default();
    for animation in document.animations() {
        for channel in animation.channels() {
            let where_ = || format!("animation {} channel {}", animation.index(), channel.index());
            let sampler = channel.sampler();
            let property = channel.target().property();
            if property == Property::MorphTargetWeights {
                posed.weight_channels += 1;
                continue;
            }
            let times = match read_accessor(root, buffers, sampler.input().index(), Expect::ScalarFloat) {
                Ok(Accessed::Scalar(v)) => v,
                Ok(_) => unreachable!("ScalarFloat reads Scalar"),
                Err(e) => return Err(format!("{}: input: {e}", where_())),
            };
            if let Some(i) = times.iter().position(|x| !x.is_finite()) {
                return Err(format!("{}: key time {i} is not finite", where_()));
            }
            if let Some(i) = times.windows(2).position(|w| w[1] <= w[0]) {
                return Err(format!(
                    "{}: key times must increase strictly, but key {} ({}) follows {}",
                    where_(),
                    i + 1,
                    times[i + 1],
                    times[i]
                ));
            }
            let times: Vec<f64> = times.into_iter().map(f64::from).collect();
            let interpolation = sampler.interpolation();
            let per_key = if interpolation == Interpolation::CubicSpline { 3 } else { 1 };
            let output = sampler.output().index();
            let (values, components): (Vec<Vec<f64>>, usize) = match property {
                Property::Rotation => match read_accessor(root, buffers, output, Expect::Vec4Rotation) {
                    Ok(Accessed::Vec4(v)) => (v.iter().map(|q| q.map(f64::from).to_vec()).collect(), 4),
                    Ok(_) => unreachable!("Vec4Rotation reads Vec4"),
                    Err(e) => return Err(format!("{}: output: {e}", where_())),
                },
                _ => match read_accessor(root, buffers, output, Expect::Vec3Float) {
                    Ok(Accessed::Vec3(v)) => (v.iter().map(|p| p.map(f64::from).to_vec()).collect(), 3),
                    Ok(_) => unreachable!("Vec3Float reads Vec3"),
                    Err(e) => return Err(format!("{}: output: {e}", where_())),
                },
            };
            if values.len() != times.len() * per_key {
                return Err(format!(
                    "{}: {} output value(s) for {} key(s) ({per_key} per key for {:?})",
                    where_(),
                    values.len(),
                    times.len(),
                    interpolation
                ));
            }
            if let Some(i) = values.iter().position(|v| v.iter().any(|c| !c.is_finite())) {
                return Err(format!("{}: output value {i} is not finite", where_()));
            }
            posed.end = posed.end.max(*times.last().expect("count >= 1"));
            let node = posed.nodes.entry(channel.target().node().index()).or_default();
            match components {
                4 => {
                    let keys = Keys::<4> {
                        times,
                        values: values.iter().map(|v| [v[0], v[1], v[2], v[3]]).collect(),
                        interpolation,
                    };
                    node.rotation = Some(rotation_at(&keys, t));
                }
                _ => {
                    let keys =
                        Keys::<3> { times, values: values.iter().map(|v| [v[0], v[1], v[2]]).collect(), interpolation };
                    let v = DVec3::from_array(keys.at(t));
                    if property == Property::Scale {
                        node.scale = Some(v);
                    } else {
                        node.translation = Some(v);
                    }
                }
            }
        }
    }
    Ok(posed)
}

/// A rotation channel at `t`: slerp for LINEAR (along the shorter arc), the spline normalised
/// for CUBICSPLINE, the key for STEP; a zero quaternion is the identity.
fn rotation_at(keys: &Keys<4>, t: f64) -> DQuat {
    let quat = |q: [f64; 4]| {
        let q = DQuat::from_array(q);
        let length = q.length();
        if length > 0.0 && length.is_finite() {
            q * (1.0 / length)
        } else {
            DQuat::IDENTITY
        }
    };
    let inside = t > keys.times[0] && t < *keys.times.last().expect("count >= 1");
    if keys.interpolation == Interpolation::Linear && inside {
        let k = keys.times.partition_point(|&key| key <= t) - 1;
        let s = (t - keys.times[k]) / (keys.times[k + 1] - keys.times[k]);
        let (a, b) = (quat(keys.values[k]), quat(keys.values[k + 1]));
        return a.slerp(b, s).normalize();
    }
    quat(keys.at(t))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keys<const N: usize>(interpolation: Interpolation, times: &[f64], values: &[[f64; N]]) -> Keys<N> {
        Keys { times: times.to_vec(), values: values.to_vec(), interpolation }
    }

    #[test]
    fn linear_and_step_keys_interpolate_and_hold_at_the_ends() {
        let k = keys(Interpolation::Linear, &[1.0, 2.0, 4.0], &[[0.0, 0.0, 0.0], [2.0, -2.0, 1.0], [4.0, 0.0, 1.0]]);
        assert_eq!(k.at(0.0), [0.0, 0.0, 0.0], "before the first key: its value");
        assert_eq!(k.at(1.5), [1.0, -1.0, 0.5]);
        assert_eq!(k.at(2.0), [2.0, -2.0, 1.0], "on a key: its value");
        assert_eq!(k.at(3.0), [3.0, -1.0, 1.0]);
        assert_eq!(k.at(9.0), [4.0, 0.0, 1.0], "after the last key: its value");
        let s = Keys { interpolation: Interpolation::Step, ..k };
        assert_eq!(s.at(1.999), [0.0, 0.0, 0.0]);
        assert_eq!(s.at(2.0), [2.0, -2.0, 1.0]);
        assert_eq!(s.at(3.99), [2.0, -2.0, 1.0]);
    }

    #[test]
    fn cubic_keys_follow_the_hermite_spline() {
        // Values 0 and 1 with zero tangents: smoothstep; with tangents 1 (per second, over an
        // interval of 2 s) the straight line 0 -> 2.
        let flat = keys(Interpolation::CubicSpline, &[0.0, 1.0], &[[9.0], [0.0], [0.0], [0.0], [1.0], [9.0]]);
        assert_eq!(flat.at(0.5), [0.5]);
        assert!((flat.at(0.25)[0] - 0.15625).abs() < 1e-12);
        let line = keys(Interpolation::CubicSpline, &[0.0, 2.0], &[[0.0], [0.0], [1.0], [1.0], [2.0], [0.0]]);
        for s in [0.3, 0.5, 1.1, 1.7] {
            assert!((line.at(s)[0] - s).abs() < 1e-12, "{s}: {:?}", line.at(s));
        }
        assert_eq!(line.at(-1.0), [0.0]);
        assert_eq!(line.at(5.0), [2.0]);
    }

    #[test]
    fn rotations_slerp_along_the_shorter_arc() {
        let half = std::f64::consts::FRAC_1_SQRT_2;
        // 0 and 90 degrees about z, the second key given as its negation (the same rotation).
        let k = keys(Interpolation::Linear, &[0.0, 1.0], &[[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, -half, -half]]);
        let q = rotation_at(&k, 0.5);
        let expected = DQuat::from_rotation_z(std::f64::consts::FRAC_PI_4);
        assert!(q.dot(expected).abs() > 1.0 - 1e-12, "{q:?}");
        let zero = keys(Interpolation::Step, &[0.0], &[[0.0, 0.0, 0.0, 0.0]]);
        assert_eq!(rotation_at(&zero, 3.0), DQuat::IDENTITY);
    }
}
