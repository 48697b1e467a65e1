from tests.services.conftest import module_stack, stack  # noqa: F401 - the same real router fixtures
