"""The paper's runs as frozen configurations and builders."""
