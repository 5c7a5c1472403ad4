//! Argument parsers (for clap's `value_parser`), with messages that say what was expected.

use std::str::FromStr;

/// Three comma-separated numbers, e.g. `0.45,-0.3,0.84` (spaces around the numbers allowed).
pub fn parse_vec3<T: FromStr>(s: &str) -> Result<[T; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!("expected three comma-separated numbers, got {s:?}"));
    }
    let mut out = Vec::with_capacity(3);
    for p in parts {
        out.push(
            p.parse::<T>()
                .map_err(|_| format!("{p:?} is not a number"))?,
        );
    }
    out.try_into()
        .map_err(|_| format!("expected three comma-separated numbers, got {s:?}"))
}

/// An image size `WIDTHxHEIGHT` (`x` or `X`), e.g. `256x256`. Range checks are the consumer's.
pub fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("{s:?}: expected WIDTHxHEIGHT, e.g. 256x256"))?;
    let p = |v: &str| {
        v.trim()
            .parse::<usize>()
            .map_err(|_| format!("{v:?} is not a pixel count"))
    };
    Ok((p(w)?, p(h)?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vectors() {
        assert_eq!(parse_vec3::<f32>("0.5,-1, 2").unwrap(), [0.5, -1.0, 2.0]);
        assert_eq!(parse_vec3::<usize>("4,5,6").unwrap(), [4, 5, 6]);
        assert!(parse_vec3::<f32>("1,2").unwrap_err().contains("three"));
        assert!(parse_vec3::<f32>("1,2,3,4").unwrap_err().contains("three"));
        assert!(parse_vec3::<f32>("1,x,3")
            .unwrap_err()
            .contains("\"x\" is not a number"));
        assert!(parse_vec3::<usize>("1,-2,3").is_err());
    }

    #[test]
    fn sizes() {
        assert_eq!(parse_size("256x128").unwrap(), (256, 128));
        assert_eq!(parse_size("3X4").unwrap(), (3, 4));
        assert!(parse_size("256").unwrap_err().contains("WIDTHxHEIGHT"));
        assert!(parse_size("ax3").unwrap_err().contains("pixel count"));
    }
}
