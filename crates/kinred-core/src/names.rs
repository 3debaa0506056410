//! Enums named by strings in configurations, files and the binding ("zoh", "reference",
//! "marble", …): one macro, [`named_enum!`], gives each its `name()`, `ALL`, `FromStr` with one
//! message shape, and `Display`.

use crate::Error;

/// Declares a fieldless enum whose variants are named by strings, with
///
/// - `name(self) -> &'static str`, the variant's string;
/// - `ALL`, every variant in declaration order;
/// - `FromStr`, the inverse of `name`: an unknown string is [`Error::Config`] on the field
///   given after the enum's name, `unknown predictor "x" (expected zoh or folp)`;
/// - `Display`, the name.
///
/// ```text
/// named_enum! {
///     /// Which predictor runs between packets.
///     pub enum PredictorKind("predictor") { Zoh = "zoh", Folp = "folp" }
/// }
/// ```
macro_rules! named_enum {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident($field:literal) {
            $($(#[$vmeta:meta])* $variant:ident = $text:literal),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        $vis enum $name {
            $($(#[$vmeta])* $variant),+
        }

        impl $name {
            /// Every variant, in declaration order.
            pub const ALL: [$name; [$($text),+].len()] = [$($name::$variant),+];

            /// The string `FromStr` accepts.
            pub fn name(self) -> &'static str {
                match self {
                    $($name::$variant => $text),+
                }
            }
        }

        impl ::std::str::FromStr for $name {
            type Err = $crate::Error;
            fn from_str(s: &str) -> $crate::Result<Self> {
                match s {
                    $($text => Ok($name::$variant),)+
                    _ => Err($crate::names::unknown($field, s, &[$($text),+])),
                }
            }
        }

        impl ::std::fmt::Display for $name {
            fn fmt(&self, f: &mut ::std::fmt::Formatter<'_>) -> ::std::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

pub(crate) use named_enum;

/// `unknown {field} "text" (expected a, b or c)`, as [`Error::Config`] on `field`.
pub(crate) fn unknown(field: &'static str, text: &str, names: &[&str]) -> Error {
    let expected = match names {
        [] => String::new(),
        [one] => one.to_string(),
        [rest @ .., last] => format!("{} or {last}", rest.join(", ")),
    };
    Error::config(field, format!("unknown {field} {text:?} (expected {expected})"))
}

#[cfg(test)]
mod tests {
    use super::*;

    named_enum! {
        /// A test enum.
        #[derive(Default)]
        enum Fruit("fruit") {
            Apple = "apple",
            #[default]
            Pear = "pear",
            Plum = "plum",
        }
    }

    #[test]
    fn names_round_trip_and_unknown_names_are_config_errors() {
        assert_eq!(Fruit::ALL, [Fruit::Apple, Fruit::Pear, Fruit::Plum]);
        for f in Fruit::ALL {
            assert_eq!(f.name().parse::<Fruit>().unwrap(), f);
            assert_eq!(f.to_string(), f.name());
        }
        assert_eq!(Fruit::default(), Fruit::Pear);
        match "fig".parse::<Fruit>() {
            Err(Error::Config { field, reason }) => {
                assert_eq!(field, "fruit");
                assert_eq!(reason, r#"unknown fruit "fig" (expected apple, pear or plum)"#);
            }
            other => panic!("{other:?}"),
        }
        assert!("Apple".parse::<Fruit>().is_err(), "names are matched exactly");
    }

    #[test]
    fn the_expected_list_reads_as_a_sentence() {
        let reason = |names: &[&str]| match unknown("x", "y", names) {
            Error::Config { reason, .. } => reason,
            e => panic!("{e:?}"),
        };
        assert_eq!(reason(&["a"]), r#"unknown x "y" (expected a)"#);
        assert_eq!(reason(&["a", "b"]), r#"unknown x "y" (expected a or b)"#);
    }
}
