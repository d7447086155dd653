//! The CPU fast path, recording: [`Tape`] runs each operation on channels-last maps like
//! [`crate::FastOps`] and keeps what its backward pass needs (the maps and which operation
//! made each), so that training on the CPU differentiates the network written once
//! ([`crate::UgNet::run`]) at the forward's speed. Batch of one; a batch is several tapes
//! whose gradients add up in one [`Gradients`].

use std::collections::BTreeMap;

use candle_core::{Device, Result, Tensor};

use crate::layers::{Conv, Up};
use crate::nhwc::{FastConv, FastUp, LayerGrads, Nhwc};
use crate::ops::Ops;

/// A map on a [`Tape`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Value(usize);

#[derive(Debug)]
enum Op<'n> {
    Input,
    Conv(&'n Conv, Vec<usize>),
    Up(&'n Up, usize),
    MaxPool(usize),
    Upsample(usize),
    Scale(usize, usize),
    Sigmoid(usize),
}

#[derive(Debug)]
struct Node<'n> {
    value: Nhwc,
    op: Op<'n>,
    /// Whether a trained parameter is upstream, i.e. a gradient must flow into it.
    grad: bool,
}

/// A recorded forward pass of the fast path (see the module docs).
pub struct Tape<'n> {
    nodes: Vec<Node<'n>>,
    trains: Box<dyn Fn(&str) -> bool + 'n>,
}

impl std::fmt::Debug for Tape<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tape").field("nodes", &self.nodes.len()).finish()
    }
}

impl<'n> Tape<'n> {
    /// An empty tape; `trains(name)` says which layers' parameters get gradients (by their
    /// name prefix, `rgb.down.0.0`): the others are not differentiated, nor is anything that
    /// only they depend on.
    pub fn new(trains: impl Fn(&str) -> bool + 'n) -> Self {
        Self { nodes: Vec::new(), trains: Box::new(trains) }
    }

    /// Puts an input map on the tape (no gradient flows into it).
    pub fn input(&mut self, map: Nhwc) -> Value {
        self.nodes.push(Node { value: map, op: Op::Input, grad: false });
        Value(self.nodes.len() - 1)
    }

    /// The map of a value.
    pub fn get(&self, v: Value) -> &Nhwc {
        &self.nodes[v.0].value
    }

    fn push(&mut self, value: Nhwc, op: Op<'n>) -> Value {
        let from = |i: &usize| self.nodes[*i].grad;
        let grad = match &op {
            Op::Input => false,
            Op::Conv(layer, inputs) => (self.trains)(layer.name()) || inputs.iter().any(from),
            Op::Up(layer, i) => (self.trains)(layer.name()) || from(i),
            Op::MaxPool(i) | Op::Upsample(i) | Op::Sigmoid(i) => from(i),
            Op::Scale(a, b) => from(a) || from(b),
        };
        self.nodes.push(Node { value, op, grad });
        Value(self.nodes.len() - 1)
    }

    /// The backward pass from the gradients of some values (`seeds`: the loss's gradient with
    /// respect to each output): every trained layer's parameter gradients are added into
    /// `grads`. Each map is freed once its gradient has gone through.
    pub fn backward(self, seeds: Vec<(Value, Nhwc)>, grads: &mut Gradients<'n>) -> Result<()> {
        let Tape { mut nodes, trains } = self;
        let mut g: Vec<Option<Nhwc>> = (0..nodes.len()).map(|_| None).collect();
        fn add(g: &mut [Option<Nhwc>], i: usize, d: Nhwc) {
            match &mut g[i] {
                Some(sum) => sum.add_assign(&d),
                slot => *slot = Some(d),
            }
        }
        for (v, seed) in seeds {
            let node =
                nodes.get(v.0).ok_or_else(|| candle_core::Error::Msg("backward: a value of another tape".into()))?;
            if (seed.h, seed.w, seed.c) != (node.value.h, node.value.w, node.value.c) {
                return Err(candle_core::Error::Msg(format!(
                    "backward: seed {}×{}×{} for a map of {}×{}×{}",
                    seed.h, seed.w, seed.c, node.value.h, node.value.w, node.value.c
                )));
            }
            add(&mut g, v.0, seed);
        }
        for i in (0..nodes.len()).rev() {
            let dy = g[i].take();
            let (before, rest) = nodes.split_at(i);
            let node = &rest[0];
            let wants = |j: usize| before[j].grad;
            if let (Some(dy), true) = (dy, node.grad) {
                match &node.op {
                    Op::Input => {}
                    Op::Conv(layer, inputs) => {
                        let parts: Vec<&Nhwc> = inputs.iter().map(|&j| &before[j].value).collect();
                        let params = trains(layer.name());
                        let r =
                            layer.fast().backward(&parts, &node.value, dy, params, inputs.iter().any(|&j| wants(j)))?;
                        let LayerGrads { weight, bias, input } = r;
                        if params {
                            grads.add(layer.name(), Layer::Conv(layer.fast()), weight, bias);
                        }
                        if let Some(dx) = input {
                            if let [j] = inputs[..] {
                                add(&mut g, j, dx);
                            } else {
                                let mut offset = 0;
                                for &j in inputs {
                                    let c = before[j].value.c;
                                    if wants(j) {
                                        add(&mut g, j, dx.channels(offset, c));
                                    }
                                    offset += c;
                                }
                            }
                        }
                    }
                    Op::Up(layer, j) => {
                        let params = trains(layer.name());
                        let r = layer.fast().backward(&before[*j].value, &node.value, &dy, params, wants(*j))?;
                        if params {
                            grads.add(layer.name(), Layer::Up(layer.fast()), r.weight, r.bias);
                        }
                        if let Some(dx) = r.input {
                            add(&mut g, *j, dx);
                        }
                    }
                    Op::MaxPool(j) => {
                        let dx = before[*j].value.max_pool2_backward(&node.value, &dy)?;
                        add(&mut g, *j, dx);
                    }
                    Op::Upsample(j) => add(&mut g, *j, Nhwc::upsample2_backward(&dy)),
                    Op::Scale(a, b) => {
                        let (da, db) = before[*a].value.scale_by_backward(&before[*b].value, &dy)?;
                        if wants(*a) {
                            add(&mut g, *a, da);
                        }
                        if wants(*b) {
                            add(&mut g, *b, db);
                        }
                    }
                    Op::Sigmoid(j) => {
                        let dx = node.value.sigmoid_backward(&dy)?;
                        add(&mut g, *j, dx);
                    }
                }
            }
            // Nothing below this node reads its map: its buffer goes back to be reused.
            drop(std::mem::replace(&mut nodes[i].value, Nhwc { h: 0, w: 0, c: 0, data: Vec::new() }));
        }
        Ok(())
    }
}

impl<'n> Ops<'n> for Tape<'n> {
    type Map = Value;

    fn conv(&mut self, layer: &'n Conv, parts: &[&Value]) -> Result<Value> {
        let maps: Vec<&Nhwc> = parts.iter().map(|v| self.get(**v)).collect();
        let out = layer.fast().forward_cat(&maps)?;
        Ok(self.push(out, Op::Conv(layer, parts.iter().map(|v| v.0).collect())))
    }
    fn up(&mut self, layer: &'n Up, x: &Value) -> Result<Value> {
        let out = layer.fast().forward(self.get(*x))?;
        Ok(self.push(out, Op::Up(layer, x.0)))
    }
    fn max_pool2(&mut self, x: &Value) -> Result<Value> {
        let out = self.get(*x).max_pool2();
        Ok(self.push(out, Op::MaxPool(x.0)))
    }
    fn upsample2(&mut self, x: &Value) -> Result<Value> {
        let out = self.get(*x).upsample2();
        Ok(self.push(out, Op::Upsample(x.0)))
    }
    fn scale_by(&mut self, x: &Value, by: &Value) -> Result<Value> {
        let out = self.get(*x).scale_by(self.get(*by));
        Ok(self.push(out, Op::Scale(x.0, by.0)))
    }
    fn sigmoid(&mut self, x: Value) -> Result<Value> {
        let out = self.get(x).clone().sigmoid();
        Ok(self.push(out, Op::Sigmoid(x.0)))
    }
}

#[derive(Debug, Clone, Copy)]
enum Layer<'n> {
    Conv(&'n FastConv),
    Up(&'n FastUp),
}

/// Parameter gradients of trained layers, summed over the tapes of a batch.
#[derive(Debug, Default)]
pub struct Gradients<'n> {
    layers: BTreeMap<String, (Layer<'n>, Vec<f32>, Vec<f32>)>,
}

impl<'n> Gradients<'n> {
    /// No gradients yet.
    pub fn new() -> Self {
        Self::default()
    }

    fn add(&mut self, name: &str, layer: Layer<'n>, weight: Vec<f32>, bias: Vec<f32>) {
        match self.layers.get_mut(name) {
            Some((_, w, b)) => {
                w.iter_mut().zip(&weight).for_each(|(a, v)| *a += v);
                b.iter_mut().zip(&bias).for_each(|(a, v)| *a += v);
            }
            None => {
                self.layers.insert(name.to_owned(), (layer, weight, bias));
            }
        }
    }

    /// The gradients as candle tensors named like the variables (`NAME.weight`, `NAME.bias`),
    /// each multiplied by `scale` (a batch mean's 1/B, say).
    pub fn into_tensors(self, scale: f32, device: &Device) -> Result<BTreeMap<String, Tensor>> {
        let mut out = BTreeMap::new();
        for (name, (layer, mut weight, mut bias)) in self.layers {
            weight.iter_mut().chain(bias.iter_mut()).for_each(|v| *v *= scale);
            let n = bias.len();
            let weight = match layer {
                Layer::Conv(c) => c.unpack_weight(weight, device)?,
                Layer::Up(u) => u.unpack_weight(weight, device)?,
            };
            out.insert(format!("{name}.weight"), weight);
            out.insert(format!("{name}.bias"), Tensor::from_vec(bias, n, device)?);
        }
        Ok(out)
    }
}
