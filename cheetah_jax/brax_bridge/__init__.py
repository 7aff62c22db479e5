"""From plans to Brax: MJCF kinematics (`kinematics`), retargeting (`retarget`), tracking in Brax
(`tracking`, `tuning`), quality measures (`quality`) and recorded demonstrations (`demos`, `cli`)."""
