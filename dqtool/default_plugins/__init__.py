"""Built-in features, registered through the plugin hooks exactly as third-party plugins are."""
