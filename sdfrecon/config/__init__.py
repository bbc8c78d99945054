"""Configuration: the root config and its resolvers (:mod:`.root`), the structured-config schemas
derived from the settings classes (:mod:`.schemas`), what every settings class shares
(:mod:`.settings_base`), the errors that name the offending key (:mod:`.errors`), the device
choice (:mod:`.device`) and the generated reference ``docs/config.md`` (:mod:`.docs`)."""
