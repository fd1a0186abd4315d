//! The named parameter registry: every tensor of the model under its
//! Metamorph state_dict name, with a trainable flag the parameter-efficient
//! methods flip, and the per-parameter gradients a backward returns.

use crate::device::TensorLike;
use std::collections::HashMap;

/// Index of a parameter in its `ParamStore` (stable for the store's life).
pub type ParamId = usize;

pub struct Param<T> {
    /// Metamorph's state_dict name, e.g. `mu_net.limb_embed.weight`.
    pub name: String,
    pub value: T,
    /// Adam updates it and backward computes its gradient only when set.
    pub trainable: bool,
    /// Never trains, whatever a method selects (a disabled positional
    /// table, log_std): `set_trainable_where` leaves it frozen.
    pub fixed: bool,
    /// The shape in a checkpoint when it differs from the in-memory one
    /// (the positional table is `[P, 1, d]` there, `[P, d]` here).
    pub file_shape: Option<Vec<usize>>,
    /// A matrix stored transposed in files (LoRA factors: `[in, r]` in
    /// memory for the kernel, peft's `[r, in]` in files).
    pub file_transposed: bool,
}

impl<T: TensorLike> Param<T> {
    /// The file's shape of this parameter.
    pub fn file_shape(&self) -> Vec<usize> {
        if let Some(s) = &self.file_shape {
            return s.clone();
        }
        let s = self.value.shape().to_vec();
        if self.file_transposed {
            vec![s[1], s[0]]
        } else {
            s
        }
    }

    /// In-memory values (row-major, in-memory shape) → file layout.
    pub fn to_file(&self, host: Vec<f32>) -> Vec<f32> {
        if self.file_transposed {
            let s = self.value.shape();
            transpose(&host, s[0], s[1])
        } else {
            host
        }
    }

    /// File layout → in-memory values.
    pub fn from_file(&self, host: Vec<f32>) -> Vec<f32> {
        if self.file_transposed {
            let s = self.value.shape();
            transpose(&host, s[1], s[0])
        } else {
            host
        }
    }
}

/// `[rows, cols]` → `[cols, rows]`.
pub fn transpose(x: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    assert_eq!(x.len(), rows * cols, "transpose: length");
    let mut y = vec![0.0; x.len()];
    for r in 0..rows {
        for c in 0..cols {
            y[c * rows + r] = x[r * cols + c];
        }
    }
    y
}

/// Parameters in registration order (the model registers them in forward order).
pub struct ParamStore<T> {
    params: Vec<Param<T>>,
    by_name: HashMap<String, ParamId>,
}

impl<T: TensorLike> Default for ParamStore<T> {
    fn default() -> Self {
        ParamStore {
            params: Vec::new(),
            by_name: HashMap::new(),
        }
    }
}

impl<T: TensorLike> ParamStore<T> {
    pub fn new() -> Self {
        Self::default()
    }

    /// Registers a parameter; panics on a duplicate name (a model bug).
    pub fn add(&mut self, name: &str, value: T, trainable: bool) -> ParamId {
        self.push(name, value, trainable, false)
    }

    /// Registers a parameter that never trains (`Param::fixed`).
    pub fn add_fixed(&mut self, name: &str, value: T) -> ParamId {
        self.push(name, value, false, true)
    }

    fn push(&mut self, name: &str, value: T, trainable: bool, fixed: bool) -> ParamId {
        assert!(
            !self.by_name.contains_key(name),
            "parameter {name} registered twice"
        );
        let id = self.params.len();
        self.params.push(Param {
            name: name.to_string(),
            value,
            trainable,
            fixed,
            file_shape: None,
            file_transposed: false,
        });
        self.by_name.insert(name.to_string(), id);
        id
    }

    pub fn len(&self) -> usize {
        self.params.len()
    }
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }
    pub fn id(&self, name: &str) -> Option<ParamId> {
        self.by_name.get(name).copied()
    }
    pub fn get(&self, id: ParamId) -> &T {
        &self.params[id].value
    }
    pub fn param(&self, id: ParamId) -> &Param<T> {
        &self.params[id]
    }
    pub fn param_mut(&mut self, id: ParamId) -> &mut Param<T> {
        &mut self.params[id]
    }
    pub fn by_name(&self, name: &str) -> Option<&Param<T>> {
        self.id(name).map(|i| &self.params[i])
    }
    pub fn name(&self, id: ParamId) -> &str {
        &self.params[id].name
    }
    pub fn trainable(&self, id: ParamId) -> bool {
        self.params[id].trainable
    }
    pub fn iter(&self) -> impl Iterator<Item = &Param<T>> {
        self.params.iter()
    }
    pub fn iter_mut(&mut self) -> impl Iterator<Item = &mut Param<T>> {
        self.params.iter_mut()
    }

    /// Sets the trainable flag of every parameter whose name satisfies `pred`
    /// (a fixed one stays frozen); returns how many matched.
    pub fn set_trainable_where(&mut self, pred: impl Fn(&str) -> bool, trainable: bool) -> usize {
        let mut n = 0;
        for p in &mut self.params {
            if pred(&p.name) {
                p.trainable = trainable && !p.fixed;
                n += 1;
            }
        }
        n
    }

    /// Total number of scalars.
    pub fn numel(&self) -> usize {
        self.params.iter().map(|p| p.value.numel()).sum()
    }
    /// Number of trainable scalars.
    pub fn trainable_numel(&self) -> usize {
        self.params
            .iter()
            .filter(|p| p.trainable)
            .map(|p| p.value.numel())
            .sum()
    }
}

/// One gradient slot per parameter of a store; `None` where none was computed
/// (frozen parameters, or parameters below the earliest trainable one).
pub struct Grads<T> {
    slots: Vec<Option<T>>,
}

impl<T> Grads<T> {
    pub fn new(n: usize) -> Self {
        Grads {
            slots: (0..n).map(|_| None).collect(),
        }
    }
    pub fn set(&mut self, id: ParamId, g: T) {
        self.slots[id] = Some(g);
    }
    /// `set_if_trainable` for a (weight, bias) or (A, B) pair.
    pub fn set_pair_if_trainable(
        &mut self,
        store: &ParamStore<T>,
        (w, b): (ParamId, ParamId),
        gw: Option<T>,
        gb: Option<T>,
    ) where
        T: TensorLike,
    {
        self.set_if_trainable(store, w, gw);
        self.set_if_trainable(store, b, gb);
    }
    /// Stores `g` (when computed) for `id` if the parameter trains.
    pub fn set_if_trainable(&mut self, store: &ParamStore<T>, id: ParamId, g: Option<T>)
    where
        T: TensorLike,
    {
        if let (true, Some(g)) = (store.trainable(id), g) {
            self.slots[id] = Some(g);
        }
    }
    pub fn get(&self, id: ParamId) -> Option<&T> {
        self.slots[id].as_ref()
    }
    pub fn take(&mut self, id: ParamId) -> Option<T> {
        self.slots[id].take()
    }
    pub fn len(&self) -> usize {
        self.slots.len()
    }
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }
    /// How many parameters got a gradient.
    pub fn count(&self) -> usize {
        self.slots.iter().filter(|s| s.is_some()).count()
    }
    /// `(id, grad)` for every computed gradient, in registration order.
    pub fn iter(&self) -> impl Iterator<Item = (ParamId, &T)> {
        self.slots
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.as_ref().map(|g| (i, g)))
    }
}
