//! Operator parameter changes: a JSON patch (the `config` queryable's and
//! the dashboard's) applied to the parameters in force, strictly (unknown
//! keys are errors) and validated, or refused naming the field.

use crate::config::Params;

/// Deep-merge `patch` into `base` (objects merge key by key; anything else replaces).
fn merge(base: &mut serde_json::Value, patch: &serde_json::Map<String, serde_json::Value>) {
    let serde_json::Value::Object(b) = base else {
        *base = serde_json::Value::Object(patch.clone());
        return;
    };
    for (k, v) in patch {
        match (b.get_mut(k), v) {
            (Some(bv @ serde_json::Value::Object(_)), serde_json::Value::Object(pv)) => merge(bv, pv),
            _ => {
                b.insert(k.clone(), v.clone());
            }
        }
    }
}

/// Apply a JSON patch to `params`, strictly (unknown keys are errors) and
/// validated.
///
/// # Errors
/// A message naming the offending field.
pub fn patched_params(params: &Params, patch: &serde_json::Map<String, serde_json::Value>) -> Result<Params, String> {
    let mut v = serde_json::to_value(params).map_err(|e| e.to_string())?;
    merge(&mut v, patch);
    let p: Params = serde_json::from_value(v).map_err(|e| format!("invalid parameters: {e}"))?;
    p.validate().map_err(|e| e.to_string())?;
    Ok(p)
}
