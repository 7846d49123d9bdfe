//! Plug-and-play: a [`ComponentRegistry`] maps a config's component `kind` to a factory,
//! so which implementation fills a box is data.

use super::*;

/// What a factory knows besides the component's own config.
pub struct FactoryContext<'a> {
    /// File or object the graph config came from (for error messages).
    pub source_name: &'a str,
    /// Base clock step, s (to turn a `period_s` parameter into ticks with
    /// [`period_ticks_from_s`]).
    pub base_dt_s: f64,
}

impl FactoryContext<'_> {
    /// Deserializes `config.params` into the implementation's parameter struct (give it
    /// `#[serde(deny_unknown_fields)]` so misspelt keys are rejected).
    ///
    /// # Errors
    /// [`AmtcError::Config`] with field `components.<name>.params` and the parser's message.
    pub fn params<T: serde::de::DeserializeOwned>(&self, config: &ComponentConfig) -> Result<T> {
        toml::Value::Table(config.params.clone())
            .try_into::<T>()
            .map_err(|e| {
                AmtcError::config(
                    self.source_name,
                    format!("components.{}.params", config.name),
                    &config.kind,
                    e.to_string(),
                )
            })
    }

    /// [`period_ticks_from_s`] with the error naming `components.<name>.params.<key>`.
    ///
    /// # Errors
    /// [`AmtcError::Config`] when `period_s` is not a whole multiple of the base step.
    pub fn period_ticks(&self, config: &ComponentConfig, key: &str, period_s: f64) -> Result<u32> {
        period_ticks_from_s(period_s, self.base_dt_s).map_err(|e| match e {
            AmtcError::Config { value, reason, .. } => AmtcError::config(
                self.source_name,
                format!("components.{}.params.{key}", config.name),
                value,
                reason,
            ),
            other => other,
        })
    }
}

/// Makes a component from its config.
pub type ComponentFactory =
    Box<dyn Fn(&ComponentConfig, &FactoryContext<'_>) -> Result<Box<dyn Component>> + Send + Sync>;

/// Which implementation a `kind` names: the table that makes the graph plug-and-play.
#[derive(Default)]
pub struct ComponentRegistry {
    pub(crate) factories: std::collections::BTreeMap<String, ComponentFactory>,
}

impl ComponentRegistry {
    /// An empty registry.
    pub fn new() -> Self {
        Self::default()
    }

    /// Registers the factory of `kind`.
    ///
    /// # Errors
    /// [`AmtcError::Config`] when `kind` is already registered.
    pub fn register<F>(&mut self, kind: impl Into<String>, factory: F) -> Result<()>
    where
        F: Fn(&ComponentConfig, &FactoryContext<'_>) -> Result<Box<dyn Component>>
            + Send
            + Sync
            + 'static,
    {
        let kind = kind.into();
        if self.factories.contains_key(&kind) {
            return Err(AmtcError::config(
                "registry",
                "kind",
                &kind,
                "kind registered twice",
            ));
        }
        self.factories.insert(kind, Box::new(factory));
        Ok(())
    }

    /// Registered kinds, sorted.
    pub fn kinds(&self) -> impl Iterator<Item = &str> {
        self.factories.keys().map(String::as_str)
    }

    /// Makes one component.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown kind (field `field.kind`); the factory's errors.
    pub fn create(
        &self,
        config: &ComponentConfig,
        field: &str,
        ctx: &FactoryContext<'_>,
    ) -> Result<Box<dyn Component>> {
        match self.factories.get(&config.kind) {
            Some(f) => f(config, ctx),
            None => Err(AmtcError::config(
                ctx.source_name,
                format!("{field}.kind"),
                &config.kind,
                format!(
                    "unknown component kind; known: {}",
                    self.kinds().collect::<Vec<_>>().join(", ")
                ),
            )),
        }
    }

    /// Makes every component of `config.components` and builds the graph.
    ///
    /// # Errors
    /// As [`ComponentRegistry::create`] and [`GraphBuilder::build`].
    pub fn build_graph(&self, config: &GraphConfig, source_name: &str) -> Result<Graph> {
        if !positive(config.base_dt_s) {
            return Err(AmtcError::config(
                source_name,
                "base_dt_s",
                config.base_dt_s,
                "must be positive and finite",
            ));
        }
        let ctx = FactoryContext {
            source_name,
            base_dt_s: config.base_dt_s,
        };
        let mut builder = GraphBuilder::new();
        builder.source_name(source_name);
        for (i, c) in config.components.iter().enumerate() {
            let component = self.create(c, &format!("components[{i}]"), &ctx)?;
            builder.add_boxed(c.name.clone(), component);
        }
        builder.build(config)
    }
}
