//! Typed plugin settings: what a plugin declares it accepts, and the resolved values a run gets.

use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt;

/// The type of a setting.
#[derive(Clone, Debug, PartialEq)]
pub enum SettingKind {
    /// A real number (integers are accepted).
    Float,
    /// An integer.
    Int,
    /// `true` or `false`.
    Bool,
    /// Free text.
    Text,
    /// One of a fixed list of words.
    Choice(&'static [&'static str]),
    /// A list of real numbers.
    FloatList,
}

impl fmt::Display for SettingKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Float => write!(f, "float"),
            Self::Int => write!(f, "integer"),
            Self::Bool => write!(f, "bool"),
            Self::Text => write!(f, "string"),
            Self::Choice(c) => write!(f, "one of {}", c.join("|")),
            Self::FloatList => write!(f, "list of floats"),
        }
    }
}

/// A resolved setting value.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum SettingValue {
    /// A real number.
    Float(f64),
    /// An integer.
    Int(i64),
    /// A flag.
    Bool(bool),
    /// Text or a choice.
    Text(String),
    /// A list of reals.
    FloatList(Vec<f64>),
}

impl fmt::Display for SettingValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Float(v) => write!(f, "{v}"),
            Self::Int(v) => write!(f, "{v}"),
            Self::Bool(v) => write!(f, "{v}"),
            Self::Text(v) => write!(f, "\"{v}\""),
            Self::FloatList(v) => write!(f, "{v:?}"),
        }
    }
}

/// One setting a plugin accepts: name, type, default, meaning.
#[derive(Clone, Debug)]
pub struct SettingSpec {
    /// Key in the manifest's `settings` (or `options`) table.
    pub name: &'static str,
    /// Its type.
    pub kind: SettingKind,
    /// The value used when the manifest does not set it.
    pub default: SettingValue,
    /// One sentence on what it does.
    pub help: &'static str,
    /// The smallest value a number (or each entry of a list) may take; `None`: any.
    pub min: Option<f64>,
}

impl SettingSpec {
    /// A float setting.
    pub fn float(name: &'static str, default: f64, help: &'static str) -> Self {
        Self {
            name,
            kind: SettingKind::Float,
            default: SettingValue::Float(default),
            help,
            min: None,
        }
    }
    /// An integer setting.
    pub fn int(name: &'static str, default: i64, help: &'static str) -> Self {
        Self {
            name,
            kind: SettingKind::Int,
            default: SettingValue::Int(default),
            help,
            min: None,
        }
    }
    /// A boolean setting.
    pub fn flag(name: &'static str, default: bool, help: &'static str) -> Self {
        Self {
            name,
            kind: SettingKind::Bool,
            default: SettingValue::Bool(default),
            help,
            min: None,
        }
    }
    /// A free-text setting.
    pub fn text(name: &'static str, default: &str, help: &'static str) -> Self {
        Self {
            name,
            kind: SettingKind::Text,
            default: SettingValue::Text(default.into()),
            help,
            min: None,
        }
    }
    /// A choice among fixed words; the default is the first.
    pub fn choice(
        name: &'static str,
        choices: &'static [&'static str],
        help: &'static str,
    ) -> Self {
        Self {
            name,
            kind: SettingKind::Choice(choices),
            default: SettingValue::Text(choices[0].into()),
            help,
            min: None,
        }
    }

    /// A list of floats, empty by default.
    pub fn list(name: &'static str, help: &'static str) -> Self {
        Self {
            name,
            kind: SettingKind::FloatList,
            default: SettingValue::FloatList(Vec::new()),
            help,
            min: None,
        }
    }
    /// The same, refusing numbers below `min` (counts, rates and tolerances: 0).
    pub fn at_least(mut self, min: f64) -> Self {
        self.min = Some(min);
        self
    }

    /// Converts a manifest value into this setting's type, or says why it cannot: the wrong
    /// type, a word not among the choices, NaN, or a number below the setting's minimum.
    pub fn accept(&self, value: &toml::Value) -> Result<SettingValue, String> {
        let accepted = self.convert(value)?;
        let numbers = match &accepted {
            SettingValue::Float(v) => vec![*v],
            SettingValue::Int(v) => vec![*v as f64],
            SettingValue::FloatList(v) => v.clone(),
            _ => Vec::new(),
        };
        if numbers.iter().any(|v| v.is_nan()) {
            return Err("NaN is not a value this setting can take".into());
        }
        if let Some(min) = self.min {
            if let Some(v) = numbers.iter().find(|&&v| v < min) {
                return Err(format!("must be at least {min}, got {v}"));
            }
        }
        Ok(accepted)
    }

    fn convert(&self, value: &toml::Value) -> Result<SettingValue, String> {
        use toml::Value as V;
        let wrong = || format!("expected {}, got {}", self.kind, describe(value));
        match (&self.kind, value) {
            (SettingKind::Float, V::Float(v)) => Ok(SettingValue::Float(*v)),
            (SettingKind::Float, V::Integer(v)) => Ok(SettingValue::Float(*v as f64)),
            (SettingKind::Int, V::Integer(v)) => Ok(SettingValue::Int(*v)),
            (SettingKind::Bool, V::Boolean(v)) => Ok(SettingValue::Bool(*v)),
            (SettingKind::Text, V::String(v)) => Ok(SettingValue::Text(v.clone())),
            (SettingKind::Choice(c), V::String(v)) => {
                if c.contains(&v.as_str()) {
                    Ok(SettingValue::Text(v.clone()))
                } else {
                    let hint = crate::suggest::did_you_mean(v, c.iter().copied());
                    Err(format!("`{v}` is not one of {}{hint}", c.join(", ")))
                }
            }
            (SettingKind::FloatList, V::Array(items)) => items
                .iter()
                .map(|i| match i {
                    V::Float(v) => Ok(*v),
                    V::Integer(v) => Ok(*v as f64),
                    _ => Err(wrong()),
                })
                .collect::<Result<Vec<_>, _>>()
                .map(SettingValue::FloatList),
            _ => Err(wrong()),
        }
    }
}

/// A short description of a TOML value's type, for error messages.
pub fn describe(value: &toml::Value) -> String {
    match value {
        toml::Value::String(s) => format!("the string \"{s}\""),
        toml::Value::Integer(i) => format!("the integer {i}"),
        toml::Value::Float(f) => format!("the float {f}"),
        toml::Value::Boolean(b) => format!("the boolean {b}"),
        toml::Value::Datetime(_) => "a date".into(),
        toml::Value::Array(_) => "a list".into(),
        toml::Value::Table(_) => "a table".into(),
    }
}

/// The resolved settings of one plugin in one run: every declared setting has a value.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Settings(pub BTreeMap<String, SettingValue>);

impl Settings {
    /// The defaults of `specs`.
    pub fn defaults(specs: &[SettingSpec]) -> Self {
        Self(
            specs
                .iter()
                .map(|s| (s.name.to_string(), s.default.clone()))
                .collect(),
        )
    }
    /// A float (or integer) setting.
    pub fn float(&self, name: &str) -> f64 {
        match self.0.get(name) {
            Some(SettingValue::Float(v)) => *v,
            Some(SettingValue::Int(v)) => *v as f64,
            other => panic!("plugin bug: setting `{name}` is not a declared float ({other:?})"),
        }
    }
    /// An integer setting.
    pub fn int(&self, name: &str) -> i64 {
        match self.0.get(name) {
            Some(SettingValue::Int(v)) => *v,
            other => panic!("plugin bug: setting `{name}` is not a declared integer ({other:?})"),
        }
    }
    /// A non-negative integer setting as usize (negative values count as 0).
    pub fn count(&self, name: &str) -> usize {
        self.int(name).max(0) as usize
    }
    /// A boolean setting.
    pub fn flag(&self, name: &str) -> bool {
        match self.0.get(name) {
            Some(SettingValue::Bool(v)) => *v,
            other => panic!("plugin bug: setting `{name}` is not a declared bool ({other:?})"),
        }
    }
    /// A text or choice setting.
    pub fn text(&self, name: &str) -> &str {
        match self.0.get(name) {
            Some(SettingValue::Text(v)) => v,
            other => panic!("plugin bug: setting `{name}` is not a declared string ({other:?})"),
        }
    }
    /// A float-list setting.
    pub fn floats(&self, name: &str) -> &[f64] {
        match self.0.get(name) {
            Some(SettingValue::FloatList(v)) => v,
            other => panic!("plugin bug: setting `{name}` is not a declared list ({other:?})"),
        }
    }
}
