from .cli import app

if __name__ == "__main__":  # not when a spawned child imports it
    app(prog_name="mvpose")
